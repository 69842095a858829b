"""Entropy-gain goal selection with a learned conditional (appendix D.3)."""

from __future__ import annotations

from typing import Any

import torch
from tensordict import NestedKey
from torch import nn
from torchrl.data import ReplayBuffer

from torchrl_mega.density import KDEDensity
from torchrl_mega.keys import GoalKeys, resolve
from torchrl_mega.selection.candidates import num_stored, stored
from torchrl_mega.selection.cutoff import QCutoff
from torchrl_mega.selection.entropy import expected_entropy_gain
from torchrl_mega.selection.selectors import (
    Candidates,
    CandidateSelector,
    QFunction,
    ReplayDensity,
    masked_argmin,
    masked_sample,
    on_cadence,
)

__all__ = ["EntropyGainSelector"]


class EntropyGainSelector(CandidateSelector):
    """The valid candidate of largest expected entropy gain (Eq. 9) under a learned ``q(g' | g)``.

    ``q(g'|g) = p(g, g') / p_bg(g)`` with two KDEs: ``p_bg`` on stored behavioural goals and ``p`` on
    concatenated (behavioural, achieved) pairs of the same transitions (dimension ``2G``), refitted every
    ``conditional_fit_every`` optimisation calls (method details: every ``T``) on ``conditional_samples``
    (10,000) pairs, and force-fitted before their first use (on the stored pairs, and on the episodes that
    have just ended when the transform hands them over with their behavioural goals, ``recent_behavioural``).
    As the reference, the ``K = num_achieved`` (10) potential achieved goals of a candidate are that
    candidate and the next ``K - 1`` of the flat list of all envs' candidates (wrapping around);
    ``q(g'_i | g_j)`` is normalised over those ``K`` (so ``p_bg(g_j)``, constant in ``i``, cancels; it is
    computed to follow the appendix). The gain is ``mean_i q(g'_i|g_j) dH(p_ag(g'_i)) / eta`` with
    ``dH(p) = p log p - (p + eta) log(p + eta)``, ``eta = 1 / (number of stored transitions)``, counting
    those of the episodes that have just ended (handed over as ``recent``: the reference has stored them
    before it selects), and ``p_ag`` the achieved-goal density model's density (the KDE's, in its z-scored
    space); for small ``eta``,
    ``dH / eta ~ -1 - log p``, the expected surprise of what pursuing a candidate achieves. Computed in
    float64.

    The pick is the reference's argmin over ``-gain`` for valid candidates and ``Q * -1e-8`` (a tiny positive
    number) for those under the cutoff: a valid candidate of positive gain beats every invalid one, and an
    invalid one beats a valid candidate of negative gain (a dense region, ``p > 1/e``). Before the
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
        conditional_fit_every: optimisation calls between refits of the two KDEs (the episode length ``T``).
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
        self._recent_pairs: tuple[torch.Tensor, torch.Tensor] | None = None  # during select() only
        self._pending = 0  # during select(): the handed-over transitions of episodes that just ended

    @property
    def conditional_fitted(self) -> bool:
        return self.behavioural_density.fitted and self.joint_density.fitted

    def optimization_step(self, step: int) -> None:
        super().optimization_step(step)
        if on_cadence(step, self.conditional_fit_every):
            self.fit_conditional()

    @torch.no_grad()
    def select(
        self, *args: torch.Tensor, recent_behavioural: torch.Tensor | None = None, **kwargs: Any
    ) -> torch.Tensor:
        """:meth:`CandidateSelector.select`; ``recent_behavioural`` (``[1, L, G]``, the behavioural goal of
        each of ``recent``'s achieved goals) lets the forced first fit of the conditional use those pairs."""
        recent, lengths = kwargs.get("recent"), kwargs.get("recent_lengths")
        self._recent_pairs = None
        # eta counts them too: the reference has stored the ended episodes before it selects
        self._pending = 0 if recent is None or lengths is None else int(lengths.sum())
        if recent is not None and recent_behavioural is not None and recent.shape[0] == 1:
            length = int(lengths.reshape(-1)[0])
            self._recent_pairs = (recent_behavioural[0, :length], recent[0, :length])
        try:
            return super().select(*args, **kwargs)
        finally:
            self._recent_pairs = None
            self._pending = 0

    @torch.no_grad()
    def fit_conditional(self, extra: tuple[torch.Tensor, torch.Tensor] | None = None) -> bool:
        """Refits ``p_bg`` and the joint KDE on fresh (behavioural, achieved) pairs drawn uniformly from the
        stored ones and ``extra`` (``([M, G], [M, G])`` pairs not yet stored); False when there are none."""
        stored_pairs = num_stored(self.replay)
        more = 0 if extra is None else int(extra[0].shape[0])
        if stored_pairs + more == 0:
            return False
        device = self.density.device
        index = torch.randint(stored_pairs + more, (self.conditional_samples,), device=device)
        if more:
            behavioural = extra[0].to(device)[(index - stored_pairs).clamp_min(0)]
            achieved = extra[1].to(device)[(index - stored_pairs).clamp_min(0)]
        if stored_pairs:
            pairs = [stored(self.replay, k) for k in (self.behavioural_key, self.candidate_key)]
            picked = [p[index.clamp_max(stored_pairs - 1).to(p.device)].to(device) for p in pairs]
            if more:
                from_extra = (index >= stored_pairs)[:, None]
                behavioural = torch.where(from_extra, behavioural.to(picked[0].dtype), picked[0])
                achieved = torch.where(from_extra, achieved.to(picked[1].dtype), picked[1])
            else:
                behavioural, achieved = picked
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
        eta = 1.0 / max(num_stored(self.replay) + self._pending, 1)
        score = expected_entropy_gain(q, p.reshape(*achieved.shape[:-2], k), eta) / (k * eta)
        return score, q

    def potential_achieved(self, goals: torch.Tensor) -> torch.Tensor:
        """``[n, N, K, G]``: for candidate ``j`` of the flat list of all envs' candidates, candidates ``j`` to
        ``j + K - 1`` (wrapping around), as the reference (the first is the candidate itself)."""
        n, num, g = goals.shape
        flat = goals.reshape(n * num, g)
        index = torch.arange(n * num, device=goals.device)[:, None] + torch.arange(
            self.num_achieved, device=goals.device
        )
        return flat[index % (n * num)].reshape(n, num, self.num_achieved, g)

    def _choose(self, ctx: Candidates) -> torch.Tensor:
        log_density = self._candidate_log_density(ctx)
        if log_density is None:
            return masked_sample(torch.zeros_like(ctx.valid, dtype=torch.float32), ctx.valid)
        if not self.conditional_fitted:
            self.fit_conditional(self._recent_pairs)  # forced before the first use, as the reference
        if not self.conditional_fitted:  # no pair anywhere yet (an empty buffer, no pairs handed over)
            return masked_argmin(log_density, ctx.valid)
        achieved = self.potential_achieved(ctx.goals)
        score, q = self.scores(ctx.goals, achieved)
        ctx.extra.update(achieved=achieved, conditional=q, score=score)
        # the reference's argmin: -gain where valid, Q * -1e-8 (tiny, positive) under the cutoff
        ranked = -score if ctx.q is None else torch.where(ctx.valid, -score, ctx.q.double() * -1e-8)
        index = ranked.argmin(-1)
        self._mean("entropy_gain_score", score.gather(1, index[:, None]))
        return index
