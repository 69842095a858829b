"""Expected entropy gain of a behavioural goal (appendix B, Proposition 1, Eq. 9); the D.6 toy conditional.

For a buffer with empirical achieved-goal distribution ``p`` over ``|B|`` entries and ``eta = 1 / |B|``,
adding one achieved goal ``g'`` changes the (unnormalised) entropy by

    ``dH(g') = p(g') log p(g') - (p(g') + eta) log(p(g') + eta)``,

and the behavioural goal maximising the expected next-step entropy maximises
``E_{g' ~ q(g'|g)} dH(g')`` (Eq. 9). The exact next-step entropy follows from ``dH``: with
``H+ = H[(p + eta 1[. = g']) / (1 + eta)]``, ``H+ = (H[p] + dH(g')) / (1 + eta) + log(1 + eta)``.
"""

from __future__ import annotations

import math

import torch

__all__ = [
    "discrete_entropy",
    "discrete_entropy_gain_scores",
    "entropy_gain",
    "expected_entropy_gain",
    "next_step_entropy",
    "toy_conditional",
]


def entropy_gain(p: torch.Tensor, eta: float | torch.Tensor) -> torch.Tensor:
    """``dH = p log p - (p + eta) log(p + eta)`` elementwise, with ``0 log 0 = 0``.

    Computed as ``-eta log(p + eta) - p log1p(eta / p)``, which keeps its precision when ``eta << p`` (a large
    buffer), where the direct difference cancels. Use float64 for buffers of millions of transitions.

    Args:
        p: probabilities (masses) ``p(g')`` of the achieved goals, any shape, ``>= 0``.
        eta: ``1 / |B|`` (a float or a tensor broadcasting with ``p``).

    Example:
        >>> import torch
        >>> p = torch.tensor([0.0, 0.25], dtype=torch.float64)
        >>> torch.allclose(entropy_gain(p, 0.25), torch.tensor([-0.25 * math.log(0.25),
        ...     0.25 * math.log(0.25) - 0.5 * math.log(0.5)], dtype=torch.float64))
        True
    """
    eta = torch.as_tensor(eta, dtype=p.dtype, device=p.device)
    positive = p > 0
    safe_p = torch.where(positive, p, torch.ones_like(p))
    tail = torch.where(positive, safe_p * torch.log1p(eta / safe_p), torch.zeros_like(p))
    return -eta * torch.log(p + eta) - tail


def expected_entropy_gain(
    q: torch.Tensor, p: torch.Tensor, eta: float | torch.Tensor, dim: int = -1
) -> torch.Tensor:
    """``sum_k q_k dH(p_k)`` along ``dim``: Eq. 9's score of a behavioural goal.

    Args:
        q: ``q(g'_k | g)``, summing to 1 along ``dim`` (the candidate achieved goals ``g'_k``).
        p: ``p_ag(g'_k)``, same shape.
        eta: ``1 / |B|``.
        dim: the dimension of the ``g'_k``.

    Example:
        >>> import torch
        >>> q = torch.tensor([[1.0, 0.0], [0.0, 1.0]], dtype=torch.float64)
        >>> p = torch.tensor([[0.5, 0.0], [0.5, 0.0]], dtype=torch.float64)
        >>> s = expected_entropy_gain(q, p, 0.5)  # a new goal (p = 0) gains more than a seen one
        >>> bool(s[1] > s[0])
        True
    """
    return (q * entropy_gain(p, eta)).sum(dim)


def discrete_entropy(counts: torch.Tensor) -> torch.Tensor:
    """Entropy ``-sum p log p`` of the empirical distribution of ``counts`` (last dim), ``0 log 0 = 0``."""
    p = counts / counts.sum(-1, keepdim=True)
    return -torch.special.xlogy(p, p).sum(-1)


def discrete_entropy_gain_scores(counts: torch.Tensor, conditional: torch.Tensor) -> torch.Tensor:
    """Eq. 9 exactly for a discrete goal space: one score per behavioural goal.

    Args:
        counts: ``[S]`` number of times each of the ``S`` goals is in the buffer (``|B| = counts.sum()``).
        conditional: ``[S_hat, S]`` with row ``g`` the distribution ``q(. | g)`` of achieved goals when
            pursuing ``g`` (rows sum to 1).

    Returns:
        ``[S_hat]``: ``sum_g' q(g'|g) dH(g')`` with ``p = counts / |B|`` and ``eta = 1 / |B|``. The argmax is
        the goal of largest expected next-step entropy (:func:`next_step_entropy`).

    Example:
        >>> import torch
        >>> counts = torch.zeros(11, dtype=torch.float64); counts[5], counts[7] = 3.0, 1.0
        >>> scores = discrete_entropy_gain_scores(counts, toy_conditional(11))
        >>> bool(scores[7] > scores[5])  # of the stored goals, the rare one at the frontier gains more
        True
    """
    counts = counts.to(conditional.dtype)
    total = counts.sum()
    return conditional @ entropy_gain(counts / total, 1.0 / total)


def next_step_entropy(counts: torch.Tensor, conditional: torch.Tensor) -> torch.Tensor:
    """Expected entropy of the buffer after adding one ``g' ~ q(.|g)``, for every ``g``: ``[S_hat]``.

    Uses ``H+ = (H[p] + dH(g')) / (1 + eta) + log(1 + eta)``; equal to enumerating every ``g'`` and computing
    the entropy of ``counts + 1[. = g']``.
    """
    counts = counts.to(conditional.dtype)
    total = float(counts.sum())
    eta = 1.0 / total
    gain = discrete_entropy_gain_scores(counts, conditional)
    return (discrete_entropy(counts) + gain) / (1.0 + eta) + math.log1p(eta)


def toy_conditional(num_goals: int, dtype: torch.dtype = torch.float64) -> torch.Tensor:
    """The D.6 toy's ``q(g'|g)`` over goals ``0 .. num_goals - 1``: ``[num_goals, num_goals]``.

    ``q = 0.4`` at ``g' = g``, ``0.2`` at ``g +- 1``, ``0.1`` at ``g +- 2``, 0 elsewhere; truncated at the
    boundaries and renormalised (the appendix uses ``num_goals = 2n + 1 = 101``).

    Example:
        >>> toy_conditional(5)[0].tolist()
        [0.5714285714285714, 0.2857142857142857, 0.14285714285714285, 0.0, 0.0]
    """
    if num_goals < 1:
        raise ValueError(f"num_goals must be positive, got {num_goals}")
    weights = {0: 0.4, 1: 0.2, -1: 0.2, 2: 0.1, -2: 0.1}
    q = torch.zeros(num_goals, num_goals, dtype=dtype)
    for offset, w in weights.items():
        q += w * torch.diag(torch.ones(num_goals - abs(offset), dtype=dtype), offset)
    return q / q.sum(-1, keepdim=True)
