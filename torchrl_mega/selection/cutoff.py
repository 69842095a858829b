"""The Q-value cutoff that removes unachievable goal candidates (appendix C, "Cutoff mechanism").

A candidate ``g`` for an episode starting in ``s0`` is *valid* when ``Q(s0, g, pi(s0, g)) >= cutoff``. The
cutoff adapts to the agent's intrinsic success over the last finished training episodes: succeeding too
often lowers it (harder goals are let in), failing too often raises it.
"""

from __future__ import annotations

import collections

import torch
from torch import nn

__all__ = ["QCutoff", "cutoff_floor", "pick_with_validity"]


def cutoff_floor(gamma: float, horizon: int, discount_cap: float = 0.99) -> float:
    """``-(1 - r^(0.8 T)) / (1 - r)`` with ``r = min(gamma, discount_cap)``: the return of failing for 80% of
    an episode of ``T`` steps, below which the cutoff never goes.

    Example:
        >>> round(cutoff_floor(0.98, 50), 4)
        -27.715
    """
    r = min(float(gamma), float(discount_cap))
    return -(1.0 - r ** (0.8 * int(horizon))) / (1.0 - r)


class QCutoff(nn.Module):
    """The adaptive cutoff on candidate Q-values.

    Rule (method details, "Goal selection", as the reference implementation runs it): the cutoff starts at
    ``start`` (-3). The intrinsic successes of finished training episodes go into a sliding window of the last
    ``window`` (10) episodes. At every SELECT round, :meth:`update` is called with that round's candidate
    Q-values *before* the episodes that ended in this round enter the window (:meth:`record` holds them until
    then); if the window is full:

    1. the floor becomes ``max(cutoff_floor(gamma, T), min(lowest candidate Q of this round, floor))``
       (the floor starts at ``start``, so it never exceeds it and a lowering never moves the cutoff up);
    2. a success rate ``>= lower_at`` (70%) lowers the cutoff by ``step`` (1), not below the floor, and
       clears the window; a rate ``<= raise_at`` (30%) raises it by ``step``, never above ``start``, and
       clears the window; otherwise the window is kept and keeps sliding.

    (An earlier version cleared the window every ``window`` episodes whether or not the cutoff moved; the
    reference clears it only when the cutoff moves.)

    All state (value, floor, window, episodes waiting for the next round) is in the ``state_dict``.

    Args:
        gamma: the agent's discount.
        horizon: episode length ``T``.

    Keyword Args:
        start: initial (and highest) value. Defaults to -3.
        window: length of the sliding window of finished episodes. Defaults to 10.
        lower_at: success rate at or above which the cutoff is lowered. Defaults to 0.7.
        raise_at: success rate at or below which the cutoff is raised. Defaults to 0.3.
        step: change per update. Defaults to 1.
        discount_cap: ``r = min(gamma, discount_cap)`` in the floor. Defaults to 0.99.

    Example:
        >>> import torch
        >>> cutoff = QCutoff(gamma=0.98, horizon=50)
        >>> cutoff.record(torch.ones(10, dtype=torch.bool))  # 10 episodes end, all intrinsically successful
        >>> cutoff.update(torch.tensor([-10.0, -1.0]))  # the next round: they enter the window
        >>> float(cutoff.value)
        -3.0
        >>> cutoff.update(torch.tensor([-10.0, -1.0]))  # the round after sees a full window: 100% -> lower
        >>> float(cutoff.value)
        -4.0
        >>> cutoff.valid(torch.tensor([-5.0, -4.0, -1.0])).tolist()
        [False, True, True]
    """

    def __init__(
        self,
        gamma: float,
        horizon: int,
        *,
        start: float = -3.0,
        window: int = 10,
        lower_at: float = 0.7,
        raise_at: float = 0.3,
        step: float = 1.0,
        discount_cap: float = 0.99,
    ) -> None:
        super().__init__()
        if window < 1:
            raise ValueError(f"window must be positive, got {window}")
        if not raise_at < lower_at:
            raise ValueError(f"raise_at ({raise_at}) must be below lower_at ({lower_at})")
        self.start = float(start)
        self.window = int(window)
        self.lower_at = float(lower_at)
        self.raise_at = float(raise_at)
        self.step = float(step)
        self.absolute_floor = cutoff_floor(gamma, horizon, discount_cap)
        self.register_buffer("value", torch.tensor(self.start, dtype=torch.float64))
        self.register_buffer("floor_value", torch.tensor(self.start, dtype=torch.float64))
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))
        # Python-side state (variable length), saved through get_extra_state: the sliding window (oldest
        # first) and the episodes that ended since the last SELECT round.
        self._successes: collections.deque[bool] = collections.deque(maxlen=self.window)
        self._pending: list[bool] = []

    @property
    def floor(self) -> float:
        """The current lower bound of the cutoff."""
        return float(self.floor_value)

    @property
    def successes(self) -> list[bool]:
        """The sliding window's intrinsic successes, oldest first (a copy)."""
        return list(self._successes)

    def valid(self, q: torch.Tensor) -> torch.Tensor:
        """``q >= cutoff`` elementwise (a bool tensor shaped like ``q``)."""
        return q >= self.value.to(q.dtype)

    @torch.no_grad()
    def record(self, intrinsic_success: torch.Tensor) -> None:
        """Finished episodes' intrinsic successes (bools, in order): they enter the window at the next
        :meth:`update`, after that round's check, as in the reference (store, then select, then log)."""
        self._pending.extend(bool(f) for f in intrinsic_success.reshape(-1).tolist())

    @torch.no_grad()
    def update(self, q: torch.Tensor) -> None:
        """One SELECT round with candidate Q-values ``q`` (any shape): check the full window, then let the
        episodes recorded since the last round into it."""
        if len(self._successes) == self.window and q.numel():
            self.floor_value.fill_(max(self.absolute_floor, min(float(q.min()), self.floor)))
            # From integer counts: float32 (7 / 10) is below 0.7, which would miss the >= threshold.
            rate = sum(self._successes) / self.window
            value = float(self.value)
            if rate >= self.lower_at:
                self.value.fill_(max(value - self.step, self.floor))
                self._successes.clear()
                self.updates += 1
            elif rate <= self.raise_at:
                self.value.fill_(min(value + self.step, self.start))
                self._successes.clear()
                self.updates += 1
        self._successes.extend(self._pending)
        self._pending = []

    def get_extra_state(self) -> dict[str, list[bool]]:
        return {"successes": list(self._successes), "pending": list(self._pending)}

    def set_extra_state(self, state: dict[str, list[bool]]) -> None:
        self._successes = collections.deque(state["successes"], maxlen=self.window)
        self._pending = list(state["pending"])

    def metrics(self) -> dict[str, float]:
        return {"cutoff": float(self.value), "cutoff_floor": self.floor}

    def extra_repr(self) -> str:
        return f"value={float(self.value)}, start={self.start}, window={self.window}, floor={self.floor:.3f}"


def pick_with_validity(
    choice: torch.Tensor, valid: torch.Tensor, q: torch.Tensor | None, rule: str = "highest_q"
) -> tuple[torch.Tensor, torch.Tensor]:
    """Replaces the pick of envs whose candidates are all invalid: returns ``(index [n], all_invalid [n])``.

    The reference scores an invalid candidate ``Q * -1e-8`` (a tiny positive number), so when no candidate
    of an env is valid, the argmin selectors (MEGA, MinQ, ...) take the one of highest Q (``rule=
    "highest_q"``) and the sampling selectors (Diverse, Achieved), which sample in proportion to the absolute
    score, sample in proportion to ``|Q|``, favouring the hardest (``rule="sample_abs_q"``).

    Args:
        choice: the selector's pick among the valid candidates of each env, ``[n]``.
        valid: ``[n, N]`` validity of every candidate.
        q: ``[n, N]`` candidate Q-values (needed only when a row has no valid candidate).
        rule: ``"highest_q"`` or ``"sample_abs_q"``.

    Example:
        >>> import torch
        >>> valid = torch.tensor([[True, False], [False, False]])
        >>> q = torch.tensor([[-1.0, -2.0], [-9.0, -5.0]])
        >>> pick_with_validity(torch.tensor([0, 0]), valid, q)[0].tolist()
        [0, 1]
    """
    if rule not in ("highest_q", "sample_abs_q"):
        raise ValueError(f"rule must be 'highest_q' or 'sample_abs_q', got {rule!r}")
    none_valid = ~valid.any(-1)
    if q is None:
        return choice, none_valid
    if rule == "highest_q":
        fallback = q.argmax(-1)
    else:
        weights = q.abs().double()
        # all-zero |Q| rows (an untrained critic) would make multinomial fail: uniform there
        weights = torch.where(weights.sum(-1, keepdim=True) > 0, weights, torch.ones_like(weights))
        fallback = torch.multinomial(weights, 1).squeeze(-1)
    return torch.where(none_valid, fallback, choice), none_valid
