"""What each run of a campaign is doing, read from its run directory and its results copy (no process
is asked and no checkpoint is read, so ``status`` is instant and safe while runs go on)."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from torchrl_mega.campaign.spec import Campaign, RunSpec
from torchrl_mega.scalars import parse_row
from torchrl_mega.training.guard import lock_holder
from torchrl_mega.training.progress import SUMMARY_FILE

__all__ = [
    "FAILURE_FILE",
    "RUN_FILE",
    "RunState",
    "campaign_states",
    "checkpoint_problem",
    "format_status",
    "run_state",
    "spec_changes",
]

FAILURE_FILE = "campaign_failure.json"  # the last launch's failure (exit status, last line of output)
RUN_FILE = "campaign_run.json"  # the campaign's overrides of the run's last launch
SCALARS = Path("logs") / "scalars"
# run states, in the order a run goes through them
QUEUED, RESUMABLE, RUNNING, FAILED, LOST, FINISHED, SOLVED = (
    "queued",
    "resumable",
    "running",
    "failed",
    "lost",
    "finished",
    "solved",
)
DONE = (FINISHED, SOLVED)


@dataclass
class RunState:
    """A run's state: ``queued`` (never started, or no checkpoint yet), ``resumable`` (stopped with a
    checkpoint), ``running`` (a live process holds its directory), ``failed`` (its last job ended with an
    error; retried by the next runner), ``lost`` (its directory is gone or holds no intact checkpoint
    although it had started: it restarts from scratch), ``finished`` (at its budget) or ``solved`` (at the
    success rule)."""

    spec: RunSpec
    state: str
    env_steps: int | None = None  # the newest logged step (or the summary's)
    speed: float | None = None  # the newest logged env steps per second
    pid: int | None = None
    summary: dict[str, Any] | None = None
    detail: str = ""

    @property
    def done(self) -> bool:
        return self.state in DONE


def _last_row(path: Path) -> tuple[int, float] | None:
    try:
        with open(path, "rb") as fh:
            fh.seek(0, os.SEEK_END)
            fh.seek(max(fh.tell() - 512, 0))
            lines = fh.read().splitlines()
    except OSError:
        return None
    return next((row for line in reversed(lines) if (row := parse_row(line)) is not None), None)


def _progress(run_dir: Path) -> tuple[int | None, float | None]:
    """``(newest logged env step, newest logged speed)``."""
    speed = _last_row(run_dir / SCALARS / "env_steps_per_s.csv")
    rows = [_last_row(p) for p in (run_dir / SCALARS).glob("*.csv")] if (run_dir / SCALARS).is_dir() else []
    steps = [row[0] for row in rows if row is not None]
    return (max(steps) if steps else None), (speed[1] if speed else None)


def _read_json(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def has_checkpoint(run_dir: Path) -> bool:
    """Whether ``run_dir`` holds a committed checkpoint (not verified: the runner's resume checks it)."""
    return any((run_dir / "checkpoints").glob("[0-9]*/MANIFEST.json")) or (run_dir / "checkpoint").exists()


def checkpoint_problem(run_dir: Path) -> str | None:
    """Why none of the run's checkpoints can be resumed (the newest one's problem), or ``None``.

    Each checkpoint's manifest and every file's size are checked (what a truncation or a full disk
    leaves), not the checksums: those the runner's resume reads (``find_checkpoint``)."""
    if (run_dir / "checkpoint").exists():  # the old layout: no manifest to check
        return None
    problems = []
    numbered = [p for p in (run_dir / "checkpoints").glob("[0-9]*") if p.name.isdigit()]
    for path in sorted(numbered, key=lambda p: int(p.name), reverse=True):
        manifest = _read_json(path / "MANIFEST.json")
        if manifest is None or not isinstance(manifest.get("files"), dict):
            problems.append(
                f"{path.name}: {'unreadable' if (path / 'MANIFEST.json').exists() else 'no'} manifest"
            )
            continue
        for name, record in manifest["files"].items():
            try:
                size = (path / name).stat().st_size
            except OSError:
                problems.append(f"{path.name}: {name} is missing")
                break
            if size != record[0]:
                problems.append(f"{path.name}: {name} has {size} bytes instead of {record[0]}")
                break
        else:
            return None
    return "; ".join(problems) if problems else None


def copy_problem(run_dir: Path, copy: Path) -> str | None:
    """What the results copy lacks of the run's artefacts (a file missing or of another size), or ``None``."""
    from torchrl_mega.campaign.results import _sources

    for rel in _sources(run_dir):
        try:
            same = (run_dir / rel).stat().st_size == (copy / rel).stat().st_size
        except OSError:
            same = False
        if not same:
            return (
                f"its results copy lacks {rel}"
                if not (copy / rel).exists()
                else f"its copy of {rel} is behind"
            )
    return None


def recorded_overrides(run_dir: Path) -> tuple[str, ...] | None:
    """The campaign's overrides the run was last launched with (``RUN_FILE``; else what Hydra recorded at
    its start), or ``None``."""
    recorded = _read_json(run_dir / RUN_FILE)
    if recorded is not None and isinstance(recorded.get("overrides"), list):
        return tuple(map(str, recorded["overrides"]))
    try:
        overrides = yaml.safe_load((run_dir / ".hydra" / "overrides.yaml").read_text())
    except (OSError, yaml.YAMLError):
        return None
    return tuple(map(str, overrides)) if isinstance(overrides, list) else None


def spec_changes(spec: RunSpec, run_dir: Path) -> dict[str, tuple[str | None, str | None]]:
    """``{key: (the run's value, the campaign file's)}`` for every setting the campaign file now gives
    otherwise than when the run was last launched (the runner's own ``torch_threads`` aside)."""
    recorded = recorded_overrides(run_dir)
    if recorded is None:
        return {}
    old, new = _settings(recorded), _settings(spec.overrides)
    keys = [k for k in dict.fromkeys([*old, *new]) if k != "torch_threads" and old.get(k) != new.get(k)]
    return {k: (old.get(k), new.get(k)) for k in keys}


def _settings(overrides: tuple[str, ...] | list[str]) -> dict[str, str]:
    out = {}
    for override in overrides:
        key, _, value = override.partition("=")
        if not key.lstrip("+~").startswith("hydra."):
            out[key.lstrip("+~")] = value
    return out


def format_changes(changes: dict[str, tuple[str | None, str | None]]) -> str:
    """``agent.hidden=[16] -> [32], train.eval_every=100 -> (unset)``."""
    return ", ".join(
        f"{k}={a if a is not None else '(unset)'} -> {b if b is not None else '(unset)'}"
        for k, (a, b) in changes.items()
    )


def _finished(spec: RunSpec, summary: dict[str, Any], detail: str = "") -> RunState:
    state = SOLVED if summary.get("end") == "solved" else FINISHED
    return RunState(spec, state, env_steps=summary.get("env_steps"), summary=summary, detail=detail)


def run_state(spec: RunSpec, runs_dir: Path, results_dir: Path) -> RunState:
    """The state of one run (see :class:`RunState`); ``detail`` also says when the campaign file changed
    since the run was launched and when a finished run's results copy is behind."""
    state = _run_state(spec, runs_dir, results_dir)
    run_dir = runs_dir / spec.name
    notes = [state.detail] if state.detail else []
    if state.done and run_dir.is_dir() and (problem := copy_problem(run_dir, results_dir / spec.name)):
        notes.append(f"{problem}: the runner copies it")
    if changes := spec_changes(spec, run_dir):
        notes.append(f"the campaign file changed since it was launched: {format_changes(changes)}")
    state.detail = "; ".join(notes)
    return state


def _run_state(spec: RunSpec, runs_dir: Path, results_dir: Path) -> RunState:
    run_dir, copy = runs_dir / spec.name, results_dir / spec.name
    if not run_dir.is_dir():
        summary = _read_json(copy / SUMMARY_FILE)
        if summary is not None:  # e.g. a fresh clone: the committed results say it finished
            return _finished(spec, summary, "run directory gone; results kept")
        if copy.is_dir():
            steps, _ = _progress(copy)
            return RunState(spec, LOST, env_steps=steps, detail="its run directory is gone")
        return RunState(spec, QUEUED)
    steps, speed = _progress(run_dir)
    pid = lock_holder(run_dir)
    if pid is not None:
        return RunState(spec, RUNNING, env_steps=steps, speed=speed, pid=pid)
    summary = _read_json(run_dir / SUMMARY_FILE)
    if summary is not None:
        return _finished(spec, summary)
    failure = _read_json(run_dir / FAILURE_FILE)
    if failure is not None:
        return RunState(spec, FAILED, env_steps=steps, detail=str(failure.get("message", "")))
    if has_checkpoint(run_dir):
        if problem := checkpoint_problem(run_dir):
            return RunState(spec, LOST, env_steps=steps, detail=f"no intact checkpoint ({problem})")
        return RunState(spec, RESUMABLE, env_steps=steps)
    return RunState(spec, QUEUED, env_steps=steps, detail="started, no checkpoint yet" if steps else "")


def campaign_states(campaign: Campaign, runs_dir: Path, results_dir: Path) -> list[RunState]:
    """Every run's state, in the campaign's priority order."""
    return [run_state(spec, runs_dir, results_dir) for spec in campaign.runs]


def describe(state: RunState) -> str:
    """One line: the run's state in words."""
    steps = f"{state.env_steps:,}" if state.env_steps is not None else "?"
    if state.state == RUNNING:
        speed = f", {state.speed:.0f} env steps/s" if state.speed else ""
        return f"running (pid {state.pid}): env step {steps}{speed}" + (
            f" ({state.detail})" if state.detail else ""
        )
    if state.state == SOLVED:
        return f"solved at env step {state.summary.get('solved_at', steps):,}" + (
            f" ({state.detail})" if state.detail else ""
        )
    if state.state == FINISHED:
        solved = state.summary.get("solved_at")
        extra = f"; success rule met at {solved:,}" if solved is not None else ""
        return f"finished at env step {steps}{extra}" + (f" ({state.detail})" if state.detail else "")
    if state.state == RESUMABLE:
        return f"stopped at env step {steps} (logged): resumes from its newest checkpoint" + (
            f" ({state.detail})" if state.detail else ""
        )
    if state.state == LOST:
        return f"lost ({state.detail}; results to env step {steps}): restarts from scratch"
    if state.state == FAILED:
        return f"failed: {state.detail} (the next runner retries it)"
    return "queued" + (f" ({state.detail})" if state.detail else "")


def format_status(campaign: Campaign, states: list[RunState], runs_dir: Path, runner: int | None) -> str:
    """The table ``status`` prints: one line per run, then the counts."""
    width = max(len(s.spec.name) for s in states)
    who = f"a runner (pid {runner}) is running it" if runner else "no runner is running it"
    lines = [f"campaign {campaign.name} ({len(states)} runs in {runs_dir}; {who})"]
    lines += [f"  {s.spec.name:<{width}}  {describe(s)}" for s in states]
    counts: dict[str, int] = {}
    for s in states:
        counts[s.state] = counts.get(s.state, 0) + 1
    lines.append("  " + ", ".join(f"{n} {state}" for state, n in counts.items()))
    return "\n".join(lines)
