"""Run bookkeeping for ``train.py``: counters, cadences, running episode statistics, and logs that agree
with the checkpoint."""

from __future__ import annotations

import json
import logging
import os
import time
from collections import deque
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase

from torchrl_mega.envs.goal_env import SUCCESS_KEY
from torchrl_mega.scalars import parse_row

log = logging.getLogger(__name__)


@dataclass
class Cadence:
    """Fires every ``every`` env steps (``every <= 0`` never fires)."""

    every: int
    next_at: int = 0

    def __post_init__(self) -> None:
        if self.next_at == 0:
            self.next_at = self.every

    def due(self, step: int) -> bool:
        if self.every <= 0 or step < self.next_at:
            return False
        while self.next_at <= step:
            self.next_at += self.every
        return True

    def reschedule(self, every: int, step: int) -> None:
        """A new period from ``step`` on (e.g. set on resume): next due at the first multiple of ``every``
        after ``step``; an unchanged period keeps its phase."""
        if every != self.every:
            self.every = every
            self.next_at = (step // every + 1) * every if every > 0 else 0


@dataclass
class RunProgress:
    """Everything about a run's progress that a checkpoint must restore."""

    env_steps: int = 0
    optim_steps: int = 0
    episodes: int = 0
    best_test_success: float = 0.0
    last_test_success: float = float("nan")
    test_success_sum: float = 0.0
    evaluations: int = 0
    success_streak: int = 0  # consecutive evaluations at or above the success rule's threshold
    solved_at: int | None = None  # env step of the evaluation that first completed the success rule
    eval_cadence: Cadence = field(default_factory=lambda: Cadence(0))
    log_cadence: Cadence = field(default_factory=lambda: Cadence(0))
    checkpoint_cadence: Cadence = field(default_factory=lambda: Cadence(0))

    @classmethod
    def every(cls, eval_every: int, log_every: int, checkpoint_every: int) -> RunProgress:
        """A fresh run's progress with its evaluation, logging and checkpoint cadences (env steps)."""
        return cls(
            eval_cadence=Cadence(eval_every),
            log_cadence=Cadence(log_every),
            checkpoint_cadence=Cadence(checkpoint_every),
        )

    def record_test(self, success: float, threshold: float = 0.9, evals: int = 3) -> None:
        """Books one evaluation's test success (last, best and running mean) and the success rule: the
        first env step at which ``evals`` consecutive evaluations reached ``threshold`` is ``solved_at``.

        Example:
            >>> progress = RunProgress()
            >>> for step, success in [(10, 0.95), (20, 0.5), (30, 0.9), (40, 1.0), (50, 0.93), (60, 1.0)]:
            ...     progress.env_steps = step
            ...     progress.record_test(success)
            >>> progress.solved_at
            50
        """
        self.last_test_success = success
        self.best_test_success = max(self.best_test_success, success)
        self.test_success_sum += success
        self.evaluations += 1
        self.success_streak = self.success_streak + 1 if success >= threshold else 0
        if self.solved_at is None and self.success_streak >= evals:
            self.solved_at = self.env_steps

    @property
    def mean_test_success(self) -> float:
        """Mean test success over all evaluations so far: the area under the learning curve, which rewards
        converging fast (what the appendix's searches select for)."""
        return self.test_success_sum / self.evaluations if self.evaluations else float("nan")

    def reschedule(self, eval_every: int, log_every: int, checkpoint_every: int) -> None:
        """Sets new cadence periods from the current step on (a resumed run's config may change them)."""
        self.eval_cadence.reschedule(eval_every, self.env_steps)
        self.log_cadence.reschedule(log_every, self.env_steps)
        self.checkpoint_cadence.reschedule(checkpoint_every, self.env_steps)

    def summary(self) -> dict[str, float | None]:
        """What ``train.py`` reports and returns to sweepers (``solved_at``: see :meth:`record_test`)."""
        return {
            "env_steps": self.env_steps,
            "optim_steps": self.optim_steps,
            "episodes": self.episodes,
            "test_success": self.last_test_success,
            "best_test_success": self.best_test_success,
            "mean_test_success": self.mean_test_success,
            "solved_at": self.solved_at,
        }

    def state_dict(self) -> dict[str, Any]:
        return asdict(self)

    def load_state_dict(self, state: dict[str, Any]) -> None:
        for key, value in state.items():
            setattr(self, key, Cadence(**value) if key.endswith("_cadence") else value)


SUMMARY_FILE = "summary.json"


def write_summary(run_dir: str | Path, summary: dict[str, Any], *, solved: bool) -> Path:
    """Writes a finished run's summary to ``<run_dir>/summary.json`` (atomically) with how it ended:
    ``"end": "solved"`` (stopped by the success rule, ``train.stop_at_success``) or ``"budget"``
    (``train.total_steps`` made). Its presence marks the run as finished.

    Example:
        >>> import tempfile
        >>> path = write_summary(tempfile.mkdtemp(), RunProgress(env_steps=5).summary(), solved=False)
        >>> json.loads(path.read_text())["end"]
        'budget'
    """
    path = Path(run_dir) / SUMMARY_FILE
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps({**summary, "end": "solved" if solved else "budget"}, indent=1) + "\n")
    os.replace(tmp, path)
    return path


class EpisodeStats:
    """Running statistics of finished training episodes (train success, intrinsic success)."""

    def __init__(self, window: int = 10) -> None:
        self.recent_intrinsic: deque[float] = deque(maxlen=window)
        self._interval: dict[str, list[float]] = {"train_success": [], "intrinsic_success": []}
        self._t0 = time.perf_counter()
        self._steps = 0  # env steps since the last flush (counted here: a resumed run starts mid-way)

    def add_batch(self, batch: TensorDictBase) -> int:
        """Reads the episodes that ended in a collector batch; returns how many ended."""
        self._steps += batch.numel()
        done = batch.get(("next", "done")).squeeze(-1)
        if not bool(done.any()):
            return 0
        success = batch.get(("next", SUCCESS_KEY)).squeeze(-1)[done]
        self._interval["train_success"] += success.float().tolist()
        intrinsic = batch.get(("next", "intrinsic_success"), None)
        if intrinsic is not None:
            values = intrinsic.squeeze(-1)[done].float().tolist()
            self._interval["intrinsic_success"] += values
            self.recent_intrinsic.extend(values)
        return int(done.sum())

    def flush(self, env_steps: int) -> dict[str, float]:
        """Means over the log interval, the env steps per second since the last flush and the torch
        threads they ran on (a campaign's time limit reads speeds per core)."""
        now = time.perf_counter()
        out = {k: sum(v) / len(v) for k, v in self._interval.items() if v}
        if self.recent_intrinsic:
            out["intrinsic_success_last10"] = sum(self.recent_intrinsic) / len(self.recent_intrinsic)
        out["env_steps_per_s"] = self._steps / max(now - self._t0, 1e-9)
        out["torch_threads"] = float(torch.get_num_threads())
        self._interval = {k: [] for k in self._interval}
        self._t0, self._steps = now, 0
        return out

    def state_dict(self) -> dict[str, Any]:
        # the last-10 window and the interval's episodes: a resumed run's next row reads as if uninterrupted
        return {
            "recent_intrinsic": list(self.recent_intrinsic),
            "interval": {k: list(v) for k, v in self._interval.items()},
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.recent_intrinsic.clear()
        self.recent_intrinsic.extend(state["recent_intrinsic"])
        self._interval = {k: list(state["interval"].get(k, [])) for k in self._interval}


class MetricMeans:
    """Sums scalar metrics on their device and averages them at log time (one host sync per key)."""

    def __init__(self) -> None:
        self._sums: dict[str, torch.Tensor] = {}
        self._counts: dict[str, int] = {}

    def add(self, metrics: TensorDictBase) -> None:
        for key, value in metrics.items():
            self._sums[key] = self._sums[key] + value if key in self._sums else value.clone()
            self._counts[key] = self._counts.get(key, 0) + 1

    def flush(self) -> dict[str, float]:
        out = {k: float(v) / self._counts[k] for k, v in self._sums.items()}
        self._sums, self._counts = {}, {}
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"sums": {k: v.detach().cpu() for k, v in self._sums.items()}, "counts": dict(self._counts)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self._sums = {k: v.clone() for k, v in state["sums"].items()}
        self._counts = dict(state["counts"])


def truncate_scalar_logs(log_dir: str | Path, step: int) -> int:
    """Drops every row after env step ``step`` from the CSV scalars under ``log_dir`` and returns how many.

    A run continuing from the checkpoint of ``step`` logs those steps again: rows beyond it were written by
    a run killed before its next checkpoint (or, for ``step=0``, by one that never made a checkpoint). A
    last row cut short by the kill goes too. A row that cannot be read (not ``step,value``) is kept where a
    row of a step up to ``step`` follows it (it is part of the run's record: a warning names its file and
    line), and dropped after the last such row. Files are rewritten aside and swapped in, so that a kill
    during this leaves either version.

    Example:
        >>> import tempfile
        >>> logs = Path(tempfile.mkdtemp())
        >>> (logs / "scalars").mkdir()
        >>> _ = (logs / "scalars" / "x.csv").write_text("100,0.5\\n200,0.25\\n300,0.125\\n400,0.")
        >>> truncate_scalar_logs(logs, 200), (logs / "scalars" / "x.csv").read_text()
        (2, '100,0.5\\n200,0.25\\n')
    """
    dropped = after = 0
    for path in sorted(Path(log_dir, "scalars").glob("*.csv")):
        if not path.is_file():  # (not a regular file: nothing to truncate)
            continue
        lines = path.read_bytes().splitlines(keepends=True)  # (bytes: a damaged row may not be text)
        steps = [_row_step(line) for line in lines]
        # the run's record ends with its last row of a step up to `step`
        end = max((i + 1 for i, s in enumerate(steps) if s is not None and s <= step), default=0)
        keep = [i < end if s is None else s <= step for i, s in enumerate(steps)]
        for i, s in enumerate(steps):
            if s is None and (i < end or lines[i].endswith(b"\n")):  # (not a last row cut short by a kill)
                previous = next((p for p in reversed(steps[:i]) if p is not None), None)
                where = "before any row" if previous is None else f"after the row of env step {previous}"
                what = "kept" if keep[i] else "dropped"
                log.warning("%s: line %d (%s) is not a 'step,value' row; %s", path, i + 1, where, what)
        if all(keep):
            continue
        dropped += keep.count(False)
        after += sum(1 for line, s in zip(lines, steps, strict=True) if s is not None and s > step)
        after += int(not lines[-1].endswith(b"\n"))  # a last row cut short: by a kill after the checkpoint
        kept = [line for line, k in zip(lines, keep, strict=True) if k]
        if kept:
            tmp = path.with_name(path.name + ".tmp")
            tmp.write_bytes(b"".join(kept))
            os.replace(tmp, path)
        else:
            path.unlink()
    if after:
        log.warning("%s: dropped %d log rows written after env step %d", log_dir, after, step)
    return dropped


def _row_step(line: bytes) -> int | None:
    """The env step of a complete ``step,value`` row, else ``None``."""
    row = parse_row(line) if line.endswith(b"\n") else None
    return None if row is None else row[0]
