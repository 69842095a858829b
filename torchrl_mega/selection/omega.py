"""OMEGA (Algorithm 2, OMEGA_SELECT): pursue the env's goal with probability alpha, else MEGA."""

from __future__ import annotations

import math

import torch
from tensordict import NestedKey
from torch import nn
from torchrl.data import ReplayBuffer

from torchrl_mega.density import KDEDensity
from torchrl_mega.keys import GoalKeys, resolve
from torchrl_mega.selection.candidates import num_stored, sample_stored, stored
from torchrl_mega.selection.cutoff import QCutoff
from torchrl_mega.selection.selectors import Candidates, MEGASelector, QFunction, ReplayDensity, on_cadence

__all__ = ["OMEGASelector", "omega_alpha"]


def omega_alpha(kl: float, bias: float = -3.0) -> float:
    """``alpha = 1 / max(b + KL(p_dg || p_ag), 1)``.

    Example:
        >>> omega_alpha(2.0), omega_alpha(5.0), omega_alpha(13.0)
        (1.0, 0.5, 0.1)
    """
    return 1.0 / max(bias + float(kl), 1.0)


class OMEGASelector(MEGASelector):
    """OMEGA: the env's desired goal with probability ``alpha`` (if its Q passes the cutoff), else MEGA.

    ``alpha = 1 / max(b + KL(p_dg || p_ag), 1)`` with ``b = -3``. Every ``kl_every`` (100) optimisation steps,
    ``kl_samples`` (1,000) past desired goals ``x`` are drawn from the buffer (its ``"env_goal"`` entries),
    a KDE ``p_dg`` is fitted on them with the achieved-goal model's normalisation (same kernel and bandwidth
    as the achieved-goal KDE), and ``KL = mean(log p_dg(x) - log p_ag(x))`` on those same samples. alpha is 0
    until the first such fit (which needs a fitted achieved-goal model).

    At episode start, per env: with probability alpha and only if ``Q(s0, g_env) >= cutoff`` (when a cutoff is
    used) the env's goal is pursued; otherwise MEGA selects. The env goal's Q is computed in the same batched
    critic call as the candidates'.

    With a flow the KL is computed in the flow's z-scored space (both log-densities share it). With RND the
    "log-density" is a negative prediction error, so the KL and alpha are only a heuristic.

    Args:
        replay: the replay buffer.
        q_function: ``Q(s, g, pi(s, g))`` for the cutoff, e.g. ``agent.q_value`` (see
            :class:`~torchrl_mega.selection.CandidateSelector`).

    Keyword Args:
        density: the achieved-goal :class:`ReplayDensity` (refitted on its own cadence).
        cutoff: a :class:`QCutoff` or ``None``.
        num_candidates: ``N``. Defaults to 100.
        bias: ``b``. Defaults to -3.
        kl_every: optimisation steps between refits of ``p_dg`` (and alpha). Defaults to 100.
        kl_samples: desired goals per refit. Defaults to 1,000.
        candidate_key: the stored entry candidates come from. Defaults to ``keys.next("achieved_goal")``.
        env_goal_key: where the buffer keeps the env's desired goals; falls back to ``keys.desired_goal``
            when the transitions have no such entry. Defaults to ``keys.env_goal``.
        keys: the :class:`~torchrl_mega.keys.GoalKeys` layout the keys default from (default layout if None).
        kernel, bandwidth: of ``p_dg``. Default to the achieved-goal KDE's (Gaussian, 0.1 otherwise).

    Example:
        >>> omega_alpha(kl=4.5, bias=-3.0)  # 1 / max(1.5, 1)
        0.6666666666666666
    """

    _mean_metrics = ("env_goal_fraction",)

    def __init__(
        self,
        replay: ReplayBuffer,
        q_function: QFunction | nn.Module | None = None,
        *,
        density: ReplayDensity,
        cutoff: QCutoff | None = None,
        num_candidates: int = 100,
        candidate_key: NestedKey | None = None,
        bias: float = -3.0,
        kl_every: int = 100,
        kl_samples: int = 1000,
        env_goal_key: NestedKey | None = None,
        keys: GoalKeys | None = None,
        kernel: str | None = None,
        bandwidth: float | None = None,
    ) -> None:
        super().__init__(
            replay,
            q_function,
            density=density,
            cutoff=cutoff,
            num_candidates=num_candidates,
            candidate_key=candidate_key,
            keys=keys,
        )
        if kl_every < 1 or kl_samples < 1:
            raise ValueError(f"kl_every and kl_samples must be positive, got {kl_every}, {kl_samples}")
        self.bias = float(bias)
        self.kl_every = int(kl_every)
        self.kl_samples = int(kl_samples)
        self.env_goal_key = resolve(keys, "env_goal", env_goal_key)
        ag_model = density.model
        ag_kde = ag_model if isinstance(ag_model, KDEDensity) else None
        kernel = kernel or (ag_kde.kernel if ag_kde is not None else "gaussian")
        bandwidth = bandwidth or (ag_kde.bandwidth if ag_kde is not None else 0.1)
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
