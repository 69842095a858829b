"""When to optimise: one step every ``optimize_every`` env steps counted across all parallel envs."""

from __future__ import annotations

from typing import Any


class OptimizationSchedule:
    """Turns collected env steps into optimisation calls and agent updates (appendix C, "Optimization").

    As the reference: an optimisation call every ``optimize_every`` env steps counted across all parallel
    envs, from the very first env step, also during the warm-up; on each call the goal selectors' models run
    their cadences (density refits, OMEGA's KL, GoalDisc), and the agent takes its update only once
    ``min_buffer`` transitions are stored. The remainder carries over between batches, so the long-run ratio
    is exactly ``1 / optimize_every`` whatever the collector's batch size. :attr:`calls` counts the calls
    (what ``selector.optimization_step`` receives, so that a cadence ``k`` fires at calls ``k``, ``2k``, ...).

    Args:
        optimize_every: env steps per optimisation call.
        min_buffer: stored transitions needed before the agent's first update. Defaults to 2500.

    Example:
        >>> s = OptimizationSchedule(optimize_every=4, min_buffer=10)
        >>> [s.calls_for(3) for _ in range(4)], s.calls  # 12 env steps: 3 calls, the remainder carries over
        ([0, 1, 1, 1], 3)
        >>> s.updates(buffer_size=5), s.updates(buffer_size=10)  # calls before min_buffer: no update
        (False, True)
    """

    def __init__(self, optimize_every: int, min_buffer: int = 2500) -> None:
        if optimize_every < 1:
            raise ValueError(f"optimize_every must be >= 1, got {optimize_every}")
        self.optimize_every = int(optimize_every)
        self.min_buffer = int(min_buffer)
        self._credit = 0
        self.calls = 0

    def calls_for(self, new_env_steps: int) -> int:
        """Optimisation calls due after ``new_env_steps`` more env steps (and books them in :attr:`calls`)."""
        self._credit += int(new_env_steps)
        calls, self._credit = divmod(self._credit, self.optimize_every)
        self.calls += calls
        return calls

    def updates(self, buffer_size: int) -> bool:
        """Whether an optimisation call updates the agent: ``min_buffer`` transitions are stored."""
        return buffer_size >= self.min_buffer

    def state_dict(self) -> dict[str, Any]:
        return {"credit": self._credit, "calls": self.calls}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._credit = int(state["credit"])
        self.calls = int(state.get("calls", 0))  # older checkpoints: the cadences' phase restarts
