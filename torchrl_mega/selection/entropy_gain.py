"""Entropy-gain goal selection with a learned conditional (appendix D.3)."""

from __future__ import annotations

import torch
from tensordict import NestedKey
from torch import nn
from torchrl.data import ReplayBuffer

from torchrl_mega.density import KDEDensity
from torchrl_mega.keys import GoalKeys, resolve
from torchrl_mega.selection.candidates import num_stored, sample_candidates, sample_stored
from torchrl_mega.selection.cutoff import QCutoff
from torchrl_mega.selection.entropy import expected_entropy_gain
from torchrl_mega.selection.selectors import (
    Candidates,
    CandidateSelector,
    QFunction,
    ReplayDensity,
    masked_argmax,
    masked_argmin,
    masked_sample,
    on_cadence,
)

__all__ = ["EntropyGainSelector"]


class EntropyGainSelector(CandidateSelector):
    """The valid candidate of largest expected entropy gain (Eq. 9) under a learned ``q(g' | g)``.

    ``q(g'|g) = p(g, g') / p_bg(g)`` with two KDEs: ``p_bg`` on stored behavioural goals and ``p`` on
    concatenated (behavioural, achieved) pairs of the same transitions (dimension ``2G``), refitted every
    ``conditional_fit_every`` optimisation steps (method details: every ``T``) on ``conditional_samples``
    (10,000) pairs. For each candidate ``g_j``, ``K = num_achieved`` (10) potential achieved goals are used:
    the candidate itself and ``K - 1`` stored achieved goals drawn uniformly; ``q(g'_i | g_j)`` is normalised
    over those ``K`` (so ``p_bg(g_j)``, constant in ``i``, cancels; it is computed to follow the appendix).
    The score is ``sum_i q(g'_i|g_j) dH(p_ag(g'_i))`` with ``dH(p) = p log p - (p + eta) log(p + eta)``,
    ``eta = 1 / (number of stored transitions)`` and ``p_ag`` the achieved-goal density model's density (the
    KDE's, in its z-scored space). For small ``eta``, ``dH / eta ~ -1 - log p``, so the score ranks
    candidates by the expected surprise of what pursuing them achieves; computed in float64.

    Before the conditional KDEs are first fitted it behaves like MEGA (lowest density), and before the
    achieved-goal model is fitted it picks uniformly among valid candidates.

    Args:
        replay: the replay buffer.
        q_function: ``Q(s, g, pi(s, g))`` for the cutoff, e.g. ``agent.q_value`` (see
            :class:`~torchrl_mega.selection.CandidateSelector`).

    Keyword Args:
        density: the achieved-goal :class:`ReplayDensity` (``p_ag``).
        cutoff: a :class:`QCutoff` or ``None``.
        num_candidates: ``N``. Defaults to 100.
        num_achieved: ``K``, potential achieved goals per candidate (one is the candidate). Defaults to 10.
        conditional_fit_every: optimisation steps between refits of the two KDEs (the episode length ``T``).
        conditional_samples: pairs per refit. Defaults to 10,000.
        kernel, bandwidth: of the two KDEs. Default to Gaussian, 0.1.
        candidate_key: the stored achieved goal (candidates, the pairs' second half). Defaults to
            ``keys.next("achieved_goal")``.
        behavioural_key: the stored behavioural goal. Defaults to ``keys.desired_goal``.
        keys: the :class:`~torchrl_mega.keys.GoalKeys` layout the keys default from (default layout if None).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100))
        >>> ag = torch.randn(50, 2)
        >>> _ = rb.extend(TensorDict({("next", "achieved_goal"): ag, "desired_goal": ag + 0.1}, [50]))
        >>> density = ReplayDensity(KDEDensity(), rb, fit_samples=500)
        >>> selector = EntropyGainSelector(
        ...     rb, density=density, conditional_fit_every=1, conditional_samples=500)
        >>> selector.optimization_step(1)
        >>> goal = selector.select(torch.zeros(2, 2), torch.zeros(2, 2), torch.zeros(2, 2))
        >>> selector.last.extra["score"].shape, selector.last.extra["conditional"].shape
        (torch.Size([2, 100]), torch.Size([2, 100, 10]))
    """

    needs_density = True
    _mean_metrics = ("entropy_gain_score",)

    def __init__(
        self,
        replay: ReplayBuffer,
        q_function: QFunction | nn.Module | None = None,
        *,
        density: ReplayDensity,
        cutoff: QCutoff | None = None,
        num_candidates: int = 100,
        candidate_key: NestedKey | None = None,
        num_achieved: int = 10,
        conditional_fit_every: int = 50,
        conditional_samples: int = 10_000,
        kernel: str = "gaussian",
        bandwidth: float = 0.1,
        behavioural_key: NestedKey | None = None,
        keys: GoalKeys | None = None,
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
        if num_achieved < 1 or conditional_fit_every < 1 or conditional_samples < 1:
            raise ValueError("num_achieved, conditional_fit_every and conditional_samples must be positive")
        self.num_achieved = int(num_achieved)
        self.conditional_fit_every = int(conditional_fit_every)
        self.conditional_samples = int(conditional_samples)
        self.behavioural_key = resolve(keys, "desired_goal", behavioural_key)
        device = density.device
        self.behavioural_density = KDEDensity(kernel=kernel, bandwidth=bandwidth).to(device)
        self.joint_density = KDEDensity(kernel=kernel, bandwidth=bandwidth).to(device)

    @property
    def conditional_fitted(self) -> bool:
        return self.behavioural_density.fitted and self.joint_density.fitted

    def optimization_step(self, step: int) -> None:
        super().optimization_step(step)
        if on_cadence(step, self.conditional_fit_every):
            self.fit_conditional()

    @torch.no_grad()
    def fit_conditional(self) -> bool:
        """Refits ``p_bg`` and the joint KDE on fresh (behavioural, achieved) pairs (False: empty buffer)."""
        if num_stored(self.replay) == 0:
            return False
        behavioural, achieved = sample_stored(
            self.replay,
            self.conditional_samples,
            [self.behavioural_key, self.candidate_key],
            device=self.density.device,
        )
        self.behavioural_density.fit(behavioural)
        self.joint_density.fit(torch.cat([behavioural, achieved], -1))
        return True

    @torch.no_grad()
    def scores(self, goals: torch.Tensor, achieved: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Expected entropy gains ``[n, N]`` and the conditional ``q [n, N, K]``.

        Args:
            goals: candidates ``[n, N, G]``.
            achieved: their potential achieved goals ``[n, N, K, G]``.
        """
        k = achieved.shape[-2]
        pairs = torch.cat([goals.unsqueeze(-2).expand_as(achieved), achieved], -1)
        log_joint = self.joint_density.log_prob(pairs)
        log_bg = self.behavioural_density.log_prob(goals).unsqueeze(-1)
        q = torch.softmax((log_joint - log_bg).double(), -1)
        p = self.density.log_prob(achieved.reshape(-1, achieved.shape[-1])).double().exp()
        eta = 1.0 / num_stored(self.replay)
        score = expected_entropy_gain(q, p.reshape(*achieved.shape[:-2], k), eta)
        return score, q

    def _choose(self, ctx: Candidates) -> torch.Tensor:
        log_density = self._candidate_log_density(ctx)
        if log_density is None:
            return masked_sample(torch.zeros_like(ctx.valid, dtype=torch.float32), ctx.valid)
        if not self.conditional_fitted:
            return masked_argmin(log_density, ctx.valid)
        n, num, g = ctx.goals.shape
        others = sample_candidates(
            self.replay, n, num * (self.num_achieved - 1), self.candidate_key, device=ctx.goals.device
        )
        achieved = torch.cat([ctx.goals.unsqueeze(2), others.reshape(n, num, self.num_achieved - 1, g)], 2)
        score, q = self.scores(ctx.goals, achieved)
        ctx.extra.update(achieved=achieved, conditional=q, score=score)
        index = masked_argmax(score, ctx.valid)
        self._mean("entropy_gain_score", score.gather(1, index[:, None]))
        return index
