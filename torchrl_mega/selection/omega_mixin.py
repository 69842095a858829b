"""OMEGA's alpha (Algorithm 2, OMEGA_SELECT): the env's goal with probability alpha, in front of a candidate
selector's pick (:class:`OMEGAMixin`; OMEGA's selectors are in ``omega.py``)."""

from __future__ import annotations

import math
from typing import Any

import torch
from tensordict import NestedKey
from torch import nn
from torchrl.data import ReplayBuffer

from torchrl_mega.density import KDEDensity
from torchrl_mega.keys import resolve
from torchrl_mega.selection.candidates import num_stored, sample_stored, stored
from torchrl_mega.selection.selectors import (
    Candidates,
    CandidateSelector,
    QFunction,
    on_cadence,
)

__all__ = ["OMEGAMixin", "omega_alpha"]


def omega_alpha(kl: float, bias: float = -3.0) -> float:
    """``alpha = 1 / max(b + KL(p_dg || p_ag), 1)``.

    Example:
        >>> omega_alpha(2.0), omega_alpha(5.0), omega_alpha(13.0)
        (1.0, 0.5, 0.1)
    """
    return 1.0 / max(bias + float(kl), 1.0)


class OMEGAMixin(CandidateSelector):
    """OMEGA's switch in front of a candidate selector's pick: the env's desired goal with probability alpha.

    Holds what :class:`~torchrl_mega.selection.OMEGASelector` describes apart from the pick itself: the
    desired-goal KDE ``p_dg``, :meth:`update_alpha` on its ``kl_every`` cadence (after the selector's own
    upkeep), the env goal's Q in the candidates' batched critic call, the switch in ``_finalize``, the
    ``omega_alpha`` / ``omega_kl`` / ``env_goal_fraction`` metrics, and ``alpha``, ``kl`` and ``p_dg`` in the
    ``state_dict``. List it before the selector whose ``_choose`` picks:
    ``class OMEGASelector(OMEGAMixin, MEGASelector)``.

    Args:
        replay: the replay buffer.
        q_function: ``Q(s, g, pi(s, g))`` for the cutoff (see :class:`CandidateSelector`).

    Keyword Args:
        dg_kernel, dg_bandwidth: of ``p_dg``. Default to the achieved-goal KDE's (Gaussian, 0.1 otherwise).
        bias: ``b``. Defaults to -3.
        kl_every: optimisation steps between refits of ``p_dg`` (and alpha). Defaults to 100.
        kl_samples: desired goals per refit. Defaults to 1,000.
        env_goal_key: where the buffer keeps the env's desired goals (``keys.desired_goal`` when the
            transitions have no such entry). Defaults to ``keys.env_goal``.
        **kwargs: the picking selector's arguments (``density`` is required).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl_mega.density import KDEDensity
        >>> from torchrl_mega.selection import DiverseSelector, ReplayDensity
        >>> class OMEGADiverse(OMEGAMixin, DiverseSelector):
        ...     '''The env's goal with probability alpha, else Diverse's pick.'''
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
        >>> ag = torch.randn(50, 2)
        >>> _ = rb.extend(TensorDict({("next", "achieved_goal"): ag, "env_goal": ag.flip(0)}, [50]))
        >>> selector = OMEGADiverse(rb, density=ReplayDensity(KDEDensity(), rb, fit_samples=500), kl_every=1)
        >>> selector.optimization_step(1)  # p_dg = p_ag: KL ~ 0, alpha = 1
        >>> selector.metrics()["omega_alpha"]
        1.0
    """

    _mean_metrics = ("env_goal_fraction",)
    needs_density = True  # p_dg is fitted with the achieved-goal model's statistics

    def __init__(
        self,
        replay: ReplayBuffer,
        q_function: QFunction | nn.Module | None = None,
        *,
        dg_kernel: str | None = None,
        dg_bandwidth: float | None = None,
        bias: float = -3.0,
        kl_every: int = 100,
        kl_samples: int = 1000,
        env_goal_key: NestedKey | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(replay, q_function, **kwargs)
        if kl_every < 1 or kl_samples < 1:
            raise ValueError(f"kl_every and kl_samples must be positive, got {kl_every}, {kl_samples}")
        self.bias = float(bias)
        self.kl_every = int(kl_every)
        self.kl_samples = int(kl_samples)
        self.env_goal_key = resolve(self.keys, "env_goal", env_goal_key)
        density = self.density
        ag_model = density.model
        ag_kde = ag_model if isinstance(ag_model, KDEDensity) else None
        kernel = dg_kernel or (ag_kde.kernel if ag_kde is not None else "gaussian")
        bandwidth = dg_bandwidth or (ag_kde.bandwidth if ag_kde is not None else 0.1)
        normalize = ag_kde.normalize if ag_kde is not None else bool(getattr(ag_model, "normalize", True))
        self.dg_density = KDEDensity(kernel=kernel, bandwidth=bandwidth, normalize=normalize).to(
            density.device
        )
        self.register_buffer("alpha", torch.zeros((), dtype=torch.float64))
        self.register_buffer("kl", torch.tensor(float("nan"), dtype=torch.float64))

    def optimization_step(self, step: int) -> None:
        super().optimization_step(step)  # the achieved-goal model first: p_dg uses its statistics
        if on_cadence(step, self.kl_every):  # calls kl_every, 2 kl_every, ... (from the first env step)
            self.update_alpha()

    @torch.no_grad()
    def update_alpha(self) -> float | None:
        """Refits ``p_dg``, re-estimates the KL and alpha; returns alpha (``None`` if it cannot yet)."""
        if self.density is None or not self.density.fitted or num_stored(self.replay) == 0:
            return None
        key = self.env_goal_key
        try:
            stored(self.replay, key)
        except KeyError:
            key = self.keys.desired_goal  # no goal-selection transform: the stored goal is the env's
        x = sample_stored(self.replay, self.kl_samples, key, device=self.density.device)
        stats = self.density.normalization()
        if stats is not None and self.dg_density.normalize:
            self.dg_density.fit(x, mean=stats[0], std=stats[1])
        else:
            self.dg_density.fit(x)
        kl = float((self.dg_density.log_prob(x).double() - self.density.log_prob(x).double()).mean())
        self.kl.fill_(kl)
        self.alpha.fill_(omega_alpha(kl, self.bias) if math.isfinite(kl) else 0.0)
        return float(self.alpha)

    def _extra_goals(self, desired_goal: torch.Tensor) -> torch.Tensor:
        return desired_goal.unsqueeze(1)

    def _finalize(self, ctx: Candidates) -> torch.Tensor:
        n = ctx.chosen.shape[0]
        keep = torch.rand(n, device=ctx.chosen.device) < self.alpha.to(ctx.chosen.device)
        if self.cutoff is not None:
            assert ctx.extra_q is not None
            keep &= self.cutoff.valid(ctx.extra_q[:, 0])
        ctx.extra["env_goal"] = keep
        self._mean("env_goal_fraction", keep.float())
        return torch.where(keep.unsqueeze(-1), ctx.desired_goal.to(ctx.chosen), ctx.chosen)

    def metrics(self) -> dict[str, float]:
        out = super().metrics()
        out["omega_alpha"] = float(self.alpha)
        if not math.isnan(float(self.kl)):
            out["omega_kl"] = float(self.kl)
        return out

    def extra_repr(self) -> str:
        return f"{super().extra_repr()}, bias={self.bias}, alpha={float(self.alpha):.4f}"
