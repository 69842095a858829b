"""The appendix D.6 toy MDP (discrete entropy gain) and its four behavioural-goal policies, batched.

Goal space ``{0 .. 2n}``; the achieved-goal buffer starts as ``{n}``. Each iteration a policy picks a
behavioural goal ``g_hat`` from the buffer, an achieved goal ``g' ~ q(.|g_hat)`` (:func:`toy_conditional`)
is drawn and added to the buffer. The buffer is held as counts ``[trials, 2n + 1]`` so that every trial
advances in one batched step. Policies (``POLICIES``):

* ``achieved``: ``g_hat`` uniform over buffer entries (``pi ∝ p_ag``);
* ``diverse``: uniform over the buffer's support (``pi ∝ p_ag p_ag^-1``);
* ``mega``: uniform among the goal(s) of minimum empirical mass in the buffer;
* ``eg``: the oracle; the goal(s) of the support of largest Eq. 9 score (exact ``q``, ``eta = 1/|B|``),
  ties broken uniformly at random.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from torchrl_mega.selection.entropy import discrete_entropy, expected_entropy_gain, toy_conditional

__all__ = [
    "POLICIES",
    "ToyRun",
    "batched_entropy_gain_scores",
    "behaviour_weights",
    "select_behaviour_goals",
    "simulate",
]

POLICIES = ("achieved", "diverse", "mega", "eg")

# Scores of mirror-image goals are equal in exact arithmetic but can differ in the last bits of a float64
# matmul; goals within this relative distance of the best score count as tied.
_TIE_RTOL = 1e-9


def batched_entropy_gain_scores(counts: torch.Tensor, conditional: torch.Tensor) -> torch.Tensor:
    """Eq. 9's score of every behavioural goal, for a batch of buffers.

    The batched form of :func:`~torchrl_mega.selection.entropy.discrete_entropy_gain_scores`, which takes a
    single buffer (it sums ``counts`` over all dimensions).

    Args:
        counts: ``[..., S]`` goal counts of each buffer (``|B|`` = the sum over the last dim, ``> 0``).
        conditional: ``[S_hat, S]``, row ``g`` is ``q(.|g)``.

    Returns:
        ``[..., S_hat]``: ``sum_g' q(g'|g) dH(g')`` with ``p = counts / |B|`` and ``eta = 1 / |B|``.

    Example:
        >>> import torch
        >>> counts = torch.zeros(2, 11, dtype=torch.float64); counts[:, 5] = 3.0; counts[1, 7] = 1.0
        >>> batched_entropy_gain_scores(counts, toy_conditional(11)).shape
        torch.Size([2, 11])
    """
    counts = counts.to(conditional.dtype)
    total = counts.sum(-1, keepdim=True)
    p = (counts / total).unsqueeze(-2)  # [..., 1, S], broadcast against the S_hat rows of q
    return expected_entropy_gain(conditional, p, (1.0 / total).unsqueeze(-1), dim=-1)


def behaviour_weights(policy: str, counts: torch.Tensor, conditional: torch.Tensor) -> torch.Tensor:
    """Unnormalised probabilities ``pi(g_hat)`` of each policy over the goals: ``[..., S]``, zero off-support.

    Args:
        policy: one of ``POLICIES``.
        counts: ``[..., S]`` goal counts of each buffer.
        conditional: ``[S, S]`` ``q(g'|g)`` (used by ``eg`` only).

    Example:
        >>> import torch
        >>> counts = torch.tensor([[0.0, 2.0, 1.0, 0.0, 0.0]], dtype=torch.float64)
        >>> behaviour_weights("mega", counts, toy_conditional(5)).tolist()
        [[0.0, 0.0, 1.0, 0.0, 0.0]]
    """
    counts = counts.to(conditional.dtype)
    support = counts > 0
    if policy == "achieved":
        return counts
    if policy == "diverse":
        return support.to(counts.dtype)
    if policy == "mega":
        masked = torch.where(support, counts, torch.full_like(counts, float("inf")))
        return (support & (masked == masked.amin(-1, keepdim=True))).to(counts.dtype)
    if policy == "eg":
        scores = batched_entropy_gain_scores(counts, conditional)
        masked = torch.where(support, scores, torch.full_like(scores, -float("inf")))
        best = masked.amax(-1, keepdim=True)
        tied = masked >= best - _TIE_RTOL * best.abs()
        return (support & tied).to(counts.dtype)
    raise ValueError(f"unknown policy {policy!r}; expected one of {POLICIES}")


def select_behaviour_goals(
    policy: str, counts: torch.Tensor, conditional: torch.Tensor, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Draw one behavioural goal per buffer from :func:`behaviour_weights`: ``[B]`` goal indices.

    Args:
        policy: one of ``POLICIES``.
        counts: ``[B, S]`` goal counts (each buffer non-empty).
        conditional: ``[S, S]`` ``q(g'|g)``.
        generator: random source for the draw (and for tie-breaking).

    Example:
        >>> import torch
        >>> counts = torch.tensor([[0.0, 0.0, 4.0, 1.0, 0.0]], dtype=torch.float64)
        >>> select_behaviour_goals("mega", counts, toy_conditional(5)).tolist()
        [3]
    """
    weights = behaviour_weights(policy, counts, conditional)
    return torch.multinomial(weights, 1, generator=generator).squeeze(-1)


@dataclass
class ToyRun:
    """Per-iteration statistics of :func:`simulate`.

    Attributes:
        entropy: ``[trials, iterations]`` entropy (nats) of the buffer's empirical distribution after each
            iteration.
        support: ``[trials, iterations]`` number of distinct goals in the buffer after each iteration.
        counts: ``[trials, iterations, 2n + 1]`` buffer counts after each iteration, or ``None`` unless
            ``record_counts``.
    """

    entropy: torch.Tensor
    support: torch.Tensor
    counts: torch.Tensor | None = None


def simulate(
    policy: str,
    n: int = 50,
    iterations: int = 1000,
    trials: int = 1,
    generator: torch.Generator | None = None,
    record_counts: bool = False,
) -> ToyRun:
    """Run the D.6 toy for ``iterations`` steps under ``policy``, all ``trials`` in lockstep.

    Args:
        policy: one of ``POLICIES``.
        n: goal space ``{0 .. 2n}``, the buffer starts as ``{n}``.
        iterations: number of goals added (after iteration ``t`` the buffer holds ``t + 1`` goals).
        trials: independent runs, simulated as one batch.
        generator: random source (behavioural-goal draws, ties and ``g' ~ q``).
        record_counts: also return the buffer counts after every iteration (for Figure 15).

    Returns:
        A :class:`ToyRun`.

    Example:
        >>> import torch
        >>> run = simulate("mega", n=5, iterations=20, trials=3, generator=torch.Generator().manual_seed(0))
        >>> run.entropy.shape, int(run.support.max()) <= 11
        (torch.Size([3, 20]), True)
    """
    if policy not in POLICIES:
        raise ValueError(f"unknown policy {policy!r}; expected one of {POLICIES}")
    num_goals = 2 * n + 1
    q = toy_conditional(num_goals)
    counts = torch.zeros(trials, num_goals, dtype=torch.float64)
    counts[:, n] = 1.0
    rows = torch.arange(trials)
    entropy = torch.empty(trials, iterations, dtype=torch.float64)
    support = torch.empty(trials, iterations, dtype=torch.long)
    history = torch.empty(trials, iterations, num_goals, dtype=torch.int32) if record_counts else None
    for t in range(iterations):
        g_hat = select_behaviour_goals(policy, counts, q, generator)
        g_new = torch.multinomial(q[g_hat], 1, generator=generator).squeeze(-1)
        counts[rows, g_new] += 1.0
        entropy[:, t] = discrete_entropy(counts)
        support[:, t] = (counts > 0).sum(-1)
        if history is not None:
            history[:, t] = counts.to(torch.int32)
    return ToyRun(entropy=entropy, support=support, counts=history)
