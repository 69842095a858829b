"""Observation / goal normalisation as in Plappert et al. (2018), used by the paper (appendix C)."""

from __future__ import annotations

from typing import Any

import torch
from torch import nn


class ObsGoalNormalizer(nn.Module):
    """Clip raw inputs, z-score them with running statistics, clip again.

    ``y = clip((clip(x, +-clip_raw) - mean) / max(sqrt(var + eps), std_min), +-clip_norm)``, per feature of
    the concatenated (observation, goal) vector. Statistics change only through :meth:`update`, which the
    training loop calls on states collected while acting, never on replayed or relabeled batches.

    The statistics are deliberately *not* parameters or buffers: TorchRL loss modules copy the parameters and
    buffers of their networks into functional (and target) copies, and the target networks must read the
    same, live statistics as the online ones. They are saved through ``get_extra_state`` (so they are in the
    owning network's ``state_dict``) and follow ``.to(device)``.

    Args:
        size: number of features.
        clip_raw: clip applied to raw inputs. Defaults to 200.
        clip_norm: clip applied after z-scoring. Defaults to 5.
        eps: added to the variance. Defaults to 1e-8 (the paper's reference code).
        std_min: a floor on the standard deviation. Defaults to 0 (none). Why one is wanted: a goal
            coordinate the env never varies (FetchPush's and FetchStack2's goal heights) has variance 0, so
            with ``eps`` alone the std is 1e-4 and an achieved goal 0.2 mm off that height (a resting or
            nudged block) is z-scored to -2: every relabeled goal is then told apart from every real one by
            that input alone, and HER stops generalising. Plappert et al.'s normaliser floors the std at 0.01
            (``train.py``'s default, ``agent.norm_std_min``).

    Example:
        >>> norm = ObsGoalNormalizer(3)
        >>> norm.update(torch.randn(1000, 3) * 10 + 4)
        >>> y = norm(torch.randn(5, 3) * 10 + 4)
        >>> bool(y.abs().max() <= 5)
        True
    """

    def __init__(
        self,
        size: int,
        clip_raw: float = 200.0,
        clip_norm: float = 5.0,
        eps: float = 1e-8,
        std_min: float = 0.0,
    ) -> None:
        super().__init__()
        self.size = size
        self.clip_raw = clip_raw
        self.clip_norm = clip_norm
        self.eps = eps
        self.std_min = std_min
        self.count = torch.zeros((), dtype=torch.float64)
        self.mean = torch.zeros(size, dtype=torch.float64)
        self.m2 = torch.zeros(size, dtype=torch.float64)
        self._refresh()

    def _refresh(self) -> None:
        var = self.m2 / self.count.clamp_min(1.0) if self.count > 0 else torch.ones_like(self.m2)
        self._mean32 = self.mean.float()
        std = (var + self.eps).sqrt().clamp_min(self.std_min)
        self._inv_std32 = std.reciprocal().float()

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Adds a batch ``[..., size]`` of raw inputs to the running statistics (Chan et al.'s merge)."""
        x = x.reshape(-1, self.size).to(self.mean.device, torch.float64).clamp(-self.clip_raw, self.clip_raw)
        n = x.shape[0]
        if n == 0:
            return
        batch_mean = x.mean(0)
        batch_m2 = ((x - batch_mean) ** 2).sum(0)
        total = self.count + n
        delta = batch_mean - self.mean
        self.mean = self.mean + delta * (n / total)
        self.m2 = self.m2 + batch_m2 + delta**2 * (self.count * n / total)
        self.count = total
        self._refresh()

    @property
    def std(self) -> torch.Tensor:
        return self._inv_std32.reciprocal()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x.clamp(-self.clip_raw, self.clip_raw)
        return ((x - self._mean32.to(x.dtype)) * self._inv_std32.to(x.dtype)).clamp(
            -self.clip_norm, self.clip_norm
        )

    def _apply(self, fn, recurse: bool = True):
        # Move the plain-tensor statistics with the module; keep them float64 whatever dtype is asked for.
        for name in ("count", "mean", "m2"):
            t = getattr(self, name)
            setattr(self, name, fn(t).to(torch.float64) if t.is_floating_point() else fn(t))
        self._refresh()
        return super()._apply(fn, recurse)

    def get_extra_state(self) -> dict[str, Any]:
        return {"count": self.count.clone(), "mean": self.mean.clone(), "m2": self.m2.clone()}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        device = self.mean.device
        self.count = state["count"].to(device, torch.float64)
        self.mean = state["mean"].to(device, torch.float64)
        self.m2 = state["m2"].to(device, torch.float64)
        self._refresh()

    def extra_repr(self) -> str:
        return (
            f"size={self.size}, clip_raw={self.clip_raw}, clip_norm={self.clip_norm}, "
            f"std_min={self.std_min}, count={int(self.count)}"
        )
