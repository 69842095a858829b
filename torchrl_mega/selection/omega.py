"""OMEGA (Algorithm 2, OMEGA_SELECT): pursue the env's goal with probability alpha, else MEGA (or, in
:class:`OMEGAEntropyGainSelector`, the learned entropy gain of appendix D.3).

Both take the alpha machinery from :class:`~torchrl_mega.selection.omega_mixin.OMEGAMixin`.
"""

from __future__ import annotations

from typing import Any

from tensordict import NestedKey
from torch import nn
from torchrl.data import ReplayBuffer

from torchrl_mega.keys import GoalKeys
from torchrl_mega.selection.cutoff import QCutoff
from torchrl_mega.selection.entropy_gain import EntropyGainSelector
from torchrl_mega.selection.omega_mixin import OMEGAMixin, omega_alpha
from torchrl_mega.selection.selectors import MEGASelector, QFunction, ReplayDensity

__all__ = ["OMEGAEntropyGainSelector", "OMEGASelector", "omega_alpha"]


class OMEGASelector(OMEGAMixin, MEGASelector):
    """OMEGA: the env's desired goal with probability ``alpha`` (if its Q passes the cutoff), else MEGA.

    ``alpha = 1 / max(b + KL(p_dg || p_ag), 1)`` with ``b = -3``. Every ``kl_every`` (100) optimisation steps,
    ``kl_samples`` (1,000) past desired goals ``x`` are drawn from the buffer (its ``"env_goal"`` entries),
    a KDE ``p_dg`` is fitted on them with the achieved-goal model's normalisation (same kernel and bandwidth
    as the achieved-goal KDE), and ``KL = mean(log p_dg(x) - log p_ag(x))`` on those same samples. alpha is 0
    until the first such fit (which needs a fitted achieved-goal model).

    At episode start, per env: with probability alpha and only if ``Q(s0, g_env) >= cutoff`` (when a cutoff is
    used) the env's goal is pursued; otherwise MEGA selects. The env goal's Q is computed in the same batched
    critic call as the candidates'. (This switch is :class:`OMEGAMixin`'s, shared with
    :class:`OMEGAEntropyGainSelector`.)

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
            bias=bias,
            kl_every=kl_every,
            kl_samples=kl_samples,
            env_goal_key=env_goal_key,
            dg_kernel=kernel,
            dg_bandwidth=bandwidth,
        )


class OMEGAEntropyGainSelector(OMEGAMixin, EntropyGainSelector):
    """OMEGA with entropy-gain picks (appendix D.3, Figure 11): the env's desired goal with probability
    ``alpha`` (if its Q passes the cutoff), else the valid candidate of largest expected entropy gain.

    alpha, its KL estimate and their cadence are :class:`OMEGASelector`'s (:class:`OMEGAMixin`); the
    candidates, the learned conditional ``q(g'|g)``, its refit cadence and the scores are
    :class:`~torchrl_mega.selection.EntropyGainSelector`'s: where the env's goal is not kept, the pick is the
    one the entropy-gain selector makes from the same candidates.

    It has two kinds of KDE, so two names for each kernel setting: ``conditional_kernel`` /
    ``conditional_bandwidth`` for the entropy gain's ``p_bg`` and joint KDEs (``EntropyGainSelector``'s
    ``kernel`` / ``bandwidth``), ``dg_kernel`` / ``dg_bandwidth`` for OMEGA's ``p_dg`` (``OMEGASelector``'s
    ``kernel`` / ``bandwidth``). A bare ``kernel=`` or ``bandwidth=`` is refused as ambiguous.

    Args:
        replay: the replay buffer.
        q_function: ``Q(s, g, pi(s, g))`` for the cutoff, e.g. ``agent.q_value``.

    Keyword Args:
        density: the achieved-goal :class:`ReplayDensity` (``p_ag``, MEGA's and OMEGA's).
        cutoff: a :class:`QCutoff` or ``None``.
        num_candidates: ``N``. Defaults to 100.
        bias, kl_every, kl_samples, env_goal_key: OMEGA's (see :class:`OMEGASelector`): ``b`` (-3), the
            refit cadence of ``p_dg`` and alpha (100), desired goals per refit (1,000), where the env's
            goals are stored.
        num_achieved, conditional_fit_every, conditional_samples, behavioural_key: the entropy gain's (see
            :class:`~torchrl_mega.selection.EntropyGainSelector`): ``K`` (10), the conditional's refit
            cadence (50: set the episode length ``T``), pairs per refit (10,000), the stored behavioural goal.
        conditional_kernel, conditional_bandwidth: of the two conditional KDEs. Default to Gaussian, 0.1.
        dg_kernel, dg_bandwidth: of ``p_dg``. Default to the achieved-goal KDE's (Gaussian, 0.1 otherwise).
        candidate_key, keys: the stored keys (see :class:`~torchrl_mega.selection.CandidateSelector`).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl_mega.density import KDEDensity
        >>> ag = torch.randn(50, 2)
        >>> data = {("next", "achieved_goal"): ag, "desired_goal": ag + 0.1, "env_goal": ag.flip(0)}
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
        >>> _ = rb.extend(TensorDict(data, [50]))
        >>> density = ReplayDensity(KDEDensity(), rb, fit_samples=500)
        >>> selector = OMEGAEntropyGainSelector(
        ...     rb, density=density, kl_every=1, conditional_fit_every=1, conditional_samples=500)
        >>> selector.optimization_step(1)  # p_ag, then q(g'|g), then p_dg and alpha
        >>> float(selector.alpha)  # the env's goals are distributed as the achieved ones
        1.0
        >>> goal = selector.select(torch.zeros(2, 2), torch.full((2, 2), 9.0), torch.zeros(2, 2))
        >>> goal.tolist(), selector.last.extra["score"].shape  # alpha 1: the env's goal
        ([[9.0, 9.0], [9.0, 9.0]], torch.Size([2, 100]))
    """

    _mean_metrics = (*OMEGAMixin._mean_metrics, *EntropyGainSelector._mean_metrics)

    def __init__(
        self,
        replay: ReplayBuffer,
        q_function: QFunction | nn.Module | None = None,
        *,
        conditional_kernel: str = "gaussian",
        conditional_bandwidth: float = 0.1,
        **kwargs: Any,
    ) -> None:
        for name in ("kernel", "bandwidth"):
            if name in kwargs:
                raise TypeError(
                    f"{type(self).__name__}: {name}= is ambiguous: pass conditional_{name}= (the entropy "
                    f"gain's q(g'|g) KDEs) or dg_{name}= (OMEGA's desired-goal KDE p_dg)"
                )
        super().__init__(
            replay, q_function, kernel=conditional_kernel, bandwidth=conditional_bandwidth, **kwargs
        )
