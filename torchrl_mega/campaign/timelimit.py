"""A runner's time limit (``run --hours H``): which runs can end before it, and how many cores each gets.

Estimates are in *core-seconds*: a run's logged speeds (``env_steps_per_s``, the speed over each log interval)
divided by the torch threads it ran on (``torch_threads``, logged beside it; 1 where a run did not log it), so
that a run measured on two threads is not taken for one that would run as fast on one core. A run's estimate
is computed from the speeds runs logged on this machine (their run directories; a results copy may come from
another machine): its own newest speed for the steps it has left; a run that has logged none yet takes the
median of the core-seconds the logged runs of the same method took (else of any method) over the same env
steps, each beyond its last row at its newest speed (the median: a run slowed by work beside it does not hold
back the rest). Rows of the random warm-up (``train.random_steps``, no learning yet, about twice as fast) are
not speeds of the run. A run with no estimate at all (no run of the campaign has logged a speed yet) may
start: its first log rows measure it. A run on ``c`` cores *fits* when ``MARGIN`` times its estimate is within
``c`` times the time left: more threads count at best linear (two threads are ~1.4x one here), so a run given
more cores than it was measured on may still be stopped at the limit, never the reverse (the margin covers
start-up, evaluations and the slower late steps).

:func:`plan_runs` chooses, in the campaign's order, up to one run per core among those that fit on one
core or have no estimate, and shares the cores among them: a run alone on two cores gets
``torch_threads=2``. When none fits, the first run that could end with every core gets them all.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from torchrl_mega.campaign.spec import Campaign, RunSpec
from torchrl_mega.plotting.runs import Series, load_config, read_scalars

__all__ = [
    "MARGIN",
    "TimeLimit",
    "estimate_seconds",
    "format_hours",
    "logged_pace",
    "plan_runs",
    "seconds_between",
]

MARGIN = 1.15
SPEED_CSV = Path("logs") / "scalars" / "env_steps_per_s.csv"
THREADS_CSV = SPEED_CSV.with_name("torch_threads.csv")


@dataclass
class TimeLimit:
    """A deadline ``hours`` from ``start`` (``time.monotonic()``; default: now).

    Example:
        >>> limit = TimeLimit(0.5)
        >>> 1799 < limit.seconds_left() <= 1800, limit.expired()
        (True, False)
        >>> limit.fits(1000.0), limit.fits(1700.0), limit.fits(None)
        (True, False, True)
    """

    hours: float
    start: float | None = None

    def __post_init__(self) -> None:
        if not (self.hours > 0 and math.isfinite(self.hours)):
            raise ValueError(f"--hours={self.hours}: must be a positive number of hours")
        self.start = time.monotonic() if self.start is None else self.start

    @property
    def deadline(self) -> float:
        return self.start + self.hours * 3600.0

    def seconds_left(self) -> float:
        return max(self.deadline - time.monotonic(), 0.0)

    def expired(self) -> bool:
        return time.monotonic() >= self.deadline

    def fits(self, seconds: float | None, cores: int = 1) -> bool:
        """Whether a run estimated to take ``seconds`` of one core (``None``: no estimate) ends in time on
        ``cores`` cores, counting them at best linear."""
        return seconds is None or MARGIN * seconds <= self.seconds_left() * cores


def format_hours(seconds: float) -> str:
    """``"1.3 h"``, ``"12 min"`` or ``"40 s"``."""
    if seconds >= 3600:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 60:.0f} min" if seconds >= 60 else f"{seconds:.0f} s"


def logged_pace(run_dir: Path) -> Series | None:
    """The speeds a run directory logged per core (``env_steps_per_s`` over ``torch_threads`` at each log
    row: env steps per core-second) after its random warm-up (``train.random_steps`` of its
    ``.hydra/config.yaml``), or ``None``.

    The warm-up's rows are left out: without learning it runs about twice as fast as the rest, so a run
    that has logged only those would look twice as fast as it is (and be started, then stopped as late).
    """
    try:
        pace = read_scalars(Path(run_dir) / SPEED_CSV)
    except (OSError, ValueError):
        return None
    try:  # (each speed row with the threads of the same row; 1 where none was logged)
        logged = read_scalars(Path(run_dir) / THREADS_CSV)
        by_step = dict(zip(logged.steps.tolist(), logged.values.tolist(), strict=True))
    except (OSError, ValueError):
        by_step = {}
    threads = np.array([max(by_step.get(step, 1.0), 1.0) for step in pace.steps.tolist()])
    ok = np.isfinite(pace.values) & (pace.values > 0) & (pace.steps > _warmup_steps(run_dir))
    return Series(pace.steps[ok], pace.values[ok] / threads[ok]) if ok.any() else None


def _warmup_steps(run_dir: Path) -> int:
    try:
        return int(load_config(run_dir).get("train", {}).get("random_steps", 0))
    except (ValueError, AttributeError, TypeError):  # (PlotInputError is a ValueError)
        return 0


def seconds_between(pace: Series, start: int, stop: int) -> float:
    """The seconds a run of this pace (env steps per second, or per core-second) takes from env step
    ``start`` to ``stop``: each log row's speed over its interval, the newest speed beyond the last row.

    Example:
        >>> pace = Series(np.array([100, 200]), np.array([10.0, 5.0]))  # 10 steps/s, then 5
        >>> seconds_between(pace, 0, 200), seconds_between(pace, 150, 400)
        (30.0, 50.0)
    """
    edges = np.r_[0, pace.steps, max(stop, int(pace.steps[-1]))].astype(np.float64)
    speeds = np.r_[pace.values, pace.values[-1]]
    lo, hi = np.clip(edges[:-1], start, stop), np.clip(edges[1:], start, stop)
    return float(np.sum((hi - lo) / speeds))


def plan_runs(estimates: Sequence[tuple[str, float | None]], cores: int, limit: TimeLimit) -> dict[str, int]:
    """``{run: torch threads}`` of the runs to run now (see the module docstring).

    Args:
        estimates: ``(run, core-seconds to its budget or None)`` in the campaign's order.
        cores: the cores the runs share (``--jobs``).
        limit: the time limit.

    Example:
        >>> limit = TimeLimit(1.0)  # an hour
        >>> plan_runs([("a", 600.0), ("b", 9000.0), ("c", 1200.0)], 2, limit)
        {'a': 1, 'c': 1}
        >>> plan_runs([("a", 600.0), ("b", 9000.0)], 2, limit)  # an idle core goes to the last run
        {'a': 2}
        >>> plan_runs([("b", 5000.0)], 2, limit)  # fits only with both cores
        {'b': 2}
        >>> plan_runs([("b", 9000.0)], 2, limit)
        {}
    """
    chosen = [name for name, seconds in estimates if limit.fits(seconds)][:cores]
    if not chosen:
        chosen = [name for name, seconds in estimates if limit.fits(seconds, cores)][:1]
    return {name: cores // len(chosen) + (i < cores % len(chosen)) for i, name in enumerate(chosen)}


def estimate_seconds(
    campaign: Campaign, spec: RunSpec, done: int, total: int, runs_dir: Path
) -> float | None:
    """Core-seconds ``spec`` needs from env step ``done`` to ``total`` (see the module docstring), or
    ``None``."""
    own = logged_pace(runs_dir / spec.name)
    if own is not None:
        return seconds_between(own, done, total)
    others = [s for s in campaign.runs if s.name != spec.name]
    same = [s for s in others if s.method.name == spec.method.name]
    for group in (same, others):
        paces = [logged_pace(runs_dir / s.name) for s in group]
        if seconds := [seconds_between(p, done, total) for p in paces if p is not None]:
            return float(np.median(seconds))
    return None
