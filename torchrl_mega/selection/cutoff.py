"""The Q-value cutoff that removes unachievable goal candidates (appendix C, "Cutoff mechanism").

A candidate ``g`` for an episode starting in ``s0`` is *valid* when ``Q(s0, g, pi(s0, g)) >= cutoff``. The
cutoff adapts to the agent's intrinsic success over the last finished training episodes: succeeding too
often lowers it (harder goals are let in), failing too often raises it.
"""

from __future__ import annotations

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

    Rule (method details, "Goal selection"): the cutoff starts at ``start`` (-3). Intrinsic successes of
    finished training episodes fill a window of ``window`` (10) episodes; when it is full the cutoff is
    updated and the window cleared: a success rate ``>= lower_at`` (70%) lowers it by ``step`` (1), a rate
    ``<= raise_at`` (30%) raises it by ``step``. It never rises above ``start`` and never falls below
    ``max(cutoff_floor(gamma, T), lowest candidate Q seen)``. That floor is itself capped at ``start``, so a
    lowering never moves the cutoff up (early on, while every candidate's Q is above -3, the floor is -3 and
    the cutoff stays there).

    Selectors report every batch of candidate Q-values through :meth:`observe` (which tracks the lowest) and
    ask :meth:`valid` which candidates pass.

    All state (value, lowest Q seen, window) is in buffers: ``state_dict`` round-trips it.

    Args:
        gamma: the agent's discount.
        horizon: episode length ``T``.

    Keyword Args:
        start: initial (and highest) value. Defaults to -3.
        window: finished episodes per update. Defaults to 10.
        lower_at: success rate at or above which the cutoff is lowered. Defaults to 0.7.
        raise_at: success rate at or below which the cutoff is raised. Defaults to 0.3.
        step: change per update. Defaults to 1.
        discount_cap: ``r = min(gamma, discount_cap)`` in the floor. Defaults to 0.99.

    Example:
        >>> import torch
        >>> cutoff = QCutoff(gamma=0.98, horizon=50)
        >>> cutoff.observe(torch.tensor([-10.0, -1.0]))
        >>> cutoff.record(torch.ones(10, dtype=torch.bool))  # 10/10 successes: lower by 1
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
        self.register_buffer("lowest_q", torch.tensor(float("inf"), dtype=torch.float64))
        self.register_buffer("_window", torch.zeros(self.window, dtype=torch.bool))
        self.register_buffer("_filled", torch.zeros((), dtype=torch.long))
        self.register_buffer("updates", torch.zeros((), dtype=torch.long))

    @property
    def floor(self) -> float:
        """The current lower bound: ``min(max(absolute floor, lowest Q seen), start)``."""
        return min(max(self.absolute_floor, float(self.lowest_q)), self.start)

    @torch.no_grad()
    def observe(self, q: torch.Tensor) -> None:
        """Records a batch of candidate Q-values (any shape) so that the floor tracks the lowest seen."""
        if q.numel():
            self.lowest_q.fill_(min(float(self.lowest_q), float(q.min())))

    def valid(self, q: torch.Tensor) -> torch.Tensor:
        """``q >= cutoff`` elementwise (a bool tensor shaped like ``q``)."""
        return q >= self.value.to(q.dtype)

    @torch.no_grad()
    def record(self, intrinsic_success: torch.Tensor) -> None:
        """Adds finished episodes' intrinsic successes (bools, in order) to the window, updating when full."""
        flags = intrinsic_success.reshape(-1).bool().cpu().tolist()
        for flag in flags:
            filled = int(self._filled)
            self._window[filled] = flag
            filled += 1
            if filled == self.window:
                # From integer counts: float32 (7 / 10) is below 0.7, which would miss the >= threshold.
                self._update(int(self._window.sum()) / self.window)
                filled = 0
            self._filled.fill_(filled)

    def _update(self, rate: float) -> None:
        value = float(self.value)
        if rate >= self.lower_at:
            value = max(value - self.step, self.floor)
        elif rate <= self.raise_at:
            value = min(value + self.step, self.start)
        self.value.fill_(value)
        self.updates += 1

    def metrics(self) -> dict[str, float]:
        return {"cutoff": float(self.value), "cutoff_floor": self.floor}

    def extra_repr(self) -> str:
        return f"value={float(self.value)}, start={self.start}, window={self.window}, floor={self.floor:.3f}"


def pick_with_validity(
    choice: torch.Tensor, valid: torch.Tensor, q: torch.Tensor | None
) -> tuple[torch.Tensor, torch.Tensor]:
    """Applies "all invalid -> highest Q": returns ``(index [n], all_invalid [n])``.

    Args:
        choice: the selector's pick among the valid candidates of each env, ``[n]``.
        valid: ``[n, N]`` validity of every candidate.
        q: ``[n, N]`` candidate Q-values (needed only when a row has no valid candidate).

    Example:
        >>> import torch
        >>> valid = torch.tensor([[True, False], [False, False]])
        >>> q = torch.tensor([[-1.0, -2.0], [-9.0, -5.0]])
        >>> pick_with_validity(torch.tensor([0, 0]), valid, q)[0].tolist()
        [0, 1]
    """
    none_valid = ~valid.any(-1)
    if q is None or not bool(none_valid.any()):
        return choice, none_valid
    return torch.where(none_valid, q.argmax(-1), choice), none_valid
