"""When to optimise: one step every ``optimize_every`` env steps counted across all parallel envs."""

from __future__ import annotations

from typing import Any


class OptimizationSchedule:
    """Turns collected env steps into optimisation steps (appendix C, "Optimization").

    Steps are counted across all parallel envs; the remainder carries over between batches, so the long-run
    ratio is exactly ``1 / optimize_every`` whatever the collector's batch size. Nothing is optimised before
    ``min_buffer`` transitions are stored.

    Args:
        optimize_every: env steps per optimisation step.
        min_buffer: stored transitions needed before the first optimisation step. Defaults to 2500.

    Example:
        >>> s = OptimizationSchedule(optimize_every=4, min_buffer=10)
        >>> [s.steps_for(3, buffer_size=100) for _ in range(4)]
        [0, 1, 0, 1]
        >>> s.steps_for(8, buffer_size=5)  # too little data yet: nothing, and no debt accrues
        0
    """

    def __init__(self, optimize_every: int, min_buffer: int = 2500) -> None:
        if optimize_every < 1:
            raise ValueError(f"optimize_every must be >= 1, got {optimize_every}")
        self.optimize_every = int(optimize_every)
        self.min_buffer = int(min_buffer)
        self._credit = 0

    def steps_for(self, new_env_steps: int, buffer_size: int) -> int:
        if buffer_size < self.min_buffer:
            return 0
        self._credit += int(new_env_steps)
        steps, self._credit = divmod(self._credit, self.optimize_every)
        return steps

    def state_dict(self) -> dict[str, Any]:
        return {"credit": self._credit}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._credit = int(state["credit"])
