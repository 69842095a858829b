"""Running mean and variance of a stream of batches, shared by the density models and the agent.

:class:`RunningMeanStd` z-scores the inputs of the online density models
(:class:`~torchrl_mega.density.OnlineDensityModel`) and holds the statistics of the agent's observation/goal
normaliser (:class:`~torchrl_mega.agent.ObsGoalNormalizer`). It depends on nothing else in the package, so
both can use it.
"""

from __future__ import annotations

import torch

__all__ = ["RunningMeanStd"]


class RunningMeanStd(torch.nn.Module):
    """Running mean and standard deviation of a stream of ``[..., D]`` batches, as state-dict buffers.

    Statistics are exact over everything seen so far (the parallel variance update of Chan et al.):
    every batch is weighted by its size, so later batches move the statistics less and less. The
    normalised value is ``(x - mean) / (std + eps)`` with the population standard deviation.

    The buffers are ``count`` (int64, so that ``.float()`` / ``.double()`` leave it exact), ``mean`` and
    ``m2`` (the sum of squared deviations), which follow the module's floating dtype. An update is tensor
    arithmetic only: on CUDA it does not synchronise with the host.

    Args:
        dim: number of features ``D``.
        eps: added to the standard deviation (:attr:`std`).
        dtype: floating dtype of ``mean`` and ``m2``; the default dtype when None.

    Example:
        >>> rms = RunningMeanStd(2)
        >>> rms.update(torch.randn(100, 2) * 3 + 1)
        >>> rms.normalize(torch.zeros(4, 2)).shape
        torch.Size([4, 2])
        >>> int(rms.count), rms.var.shape
        (100, torch.Size([2]))
    """

    def __init__(self, dim: int, eps: float = 1e-4, dtype: torch.dtype | None = None) -> None:
        super().__init__()
        self.eps = float(eps)
        self.register_buffer("count", torch.zeros((), dtype=torch.int64))
        self.register_buffer("mean", torch.zeros(dim, dtype=dtype))
        self.register_buffer("m2", torch.zeros(dim, dtype=dtype))

    @property
    def var(self) -> torch.Tensor:
        """Population variance ``m2 / count`` (0 before any update)."""
        return self.m2 / self.count.clamp_min(1)

    @property
    def std(self) -> torch.Tensor:
        """Population standard deviation plus ``eps`` (``eps`` before any update)."""
        return self.var.sqrt() + self.eps

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Merges the batch ``x`` of shape ``[..., D]`` (moved to the statistics' device and dtype)."""
        x = x.reshape(-1, self.mean.shape[-1]).to(device=self.mean.device, dtype=self.mean.dtype)
        n_b = x.shape[0]
        if n_b == 0:
            return
        mean_b = x.mean(0)
        m2_b = (x - mean_b).square().sum(0)
        n_a = self.count.to(self.mean.dtype)
        total = n_a + n_b
        delta = mean_b - self.mean
        self.mean.add_(delta * (n_b / total))
        self.m2.add_(m2_b + delta.square() * (n_a * n_b / total))
        self.count.add_(n_b)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        """``(x - mean) / (std + eps)``, computed in the dtype of ``x``."""
        return (x - self.mean.to(x.dtype)) / self.std.to(x.dtype)

    def extra_repr(self) -> str:
        return f"dim={self.mean.shape[-1]}, eps={self.eps}"
