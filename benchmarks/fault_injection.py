"""Kill -9 a short train.py run at random moments, resume it each time, and check what every resume gets.

    python benchmarks/fault_injection.py [--kills 24] [--steps 4000] [--seed 0] [--max-delay 12] \
        [--workdir DIR] [-- more train.py overrides]

A tiny PointMaze / MEGA run (``TINY``, a checkpoint every 200 env steps) is started and SIGKILLed; every
later trial resumes it with ``train.py resume=<run dir>`` and kills that too. Kills alternate between a
random moment (0 to ``--max-delay`` s after the start: start-up, resume, training, evaluation, a checkpoint)
and a moment inside a checkpoint save (0 to 120 ms after its ``.partial`` directory appears). After each kill
the run directory is checked:

* checkpoint: one is found unless none was ever committed, it is the newest committed one, and it is never
  older than the one found after the previous kill;
* counters, weights, buffer: loaded into train.py's own objects (its factories, ``load_checkpoint``,
  ``restore_training_state``), they equal what the checkpoint's files hold; and the counters agree with each
  other: normaliser count == env steps == stored + pending transitions (the buffer holds the whole run);
* logs: every ``train.log_every`` step up to the checkpoint's is logged, and the rows of its step hold its
  optimisation-step count and buffer size.

After the last kill the run is resumed to its end without one and checked the same way. A run that finishes
before its kill is checked too, and the next trial starts a new one. Exits 1 if any check fails.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[1]
CHECKPOINT_EVERY, LOG_EVERY = 200, 100
TINY = [
    "env=pointmaze",
    "selector=mega",
    "agent.hidden=[16,16]",
    "train.batch_size=32",
    "train.random_steps=200",
    "train.min_buffer=200",
    "train.eval_every=500",
    "train.eval_episodes=2",
    "train.eval_envs=2",
    f"train.log_every={LOG_EVERY}",
    f"train.checkpoint_every={CHECKPOINT_EVERY}",
    "train.progress=false",
    "torch_threads=1",
]
SAVE_WINDOW = 0.12  # s after a save's .partial directory appears: its writing (~30-100 ms), pointer, pruning
CHECKS = ("checkpoint", "counters", "weights", "buffer", "logs")


@dataclass
class Trial:
    """One kill (or the final uninterrupted resume) and what the run directory held afterwards."""

    index: int
    mode: str  # "random", "checkpoint" or "final"
    delay: float = float("nan")  # s from the start to the kill
    cut: str = ""  # what the kill interrupted, as the run directory shows it
    resumes_from: str = "-"
    env_steps: int | None = None
    optim_steps: int | None = None
    failures: dict[str, str] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.failures


# -- one trial ----------------------------------------------------------------------------------------------
def _launch(run_dir: Path, workdir: Path, index: int, fresh: bool, steps: int, overrides: list[str]):
    args = [*TINY, f"train.total_steps={steps}", *overrides, f"hydra.run.dir={run_dir}"]
    if not fresh:  # a resume takes the run's own config; its hydra files go elsewhere
        args = [f"resume={run_dir}", f"hydra.run.dir={workdir / 'hydra' / str(index)}", "torch_threads=1"]
    out = open(workdir / "output" / f"{index:03d}.txt", "w")  # noqa: SIM115 - closed by the caller
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "HYDRA_FULL_ERROR": "0"}
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "train.py"), *args], cwd=workdir, env=env, stdout=out, stderr=out
    )
    return proc, out


def _entries(root: Path) -> set[str]:
    try:
        return {entry.name for entry in os.scandir(root)}
    except FileNotFoundError:
        return set()


def _kill(
    proc: subprocess.Popen, root: Path, mode: str, rng: random.Random, max_delay: float, seen: set[str]
) -> tuple[float, bool]:
    """SIGKILLs ``proc`` at the trial's moment; returns ``(s after the start, whether it ended first)``."""
    start = time.monotonic()
    if mode == "random":
        deadline = start + rng.uniform(0.0, max_delay)
        while time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.005)
    else:  # inside the next save: wait for a .partial directory this trial has not seen yet
        while proc.poll() is None and not any(
            name.endswith(".partial") and name not in seen for name in _entries(root)
        ):
            time.sleep(0.001)
        deadline = time.monotonic() + rng.uniform(0.0, SAVE_WINDOW)
        while time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.001)
    ended = proc.poll() is not None
    if not ended:
        proc.send_signal(signal.SIGKILL)
    proc.wait()
    return time.monotonic() - start, ended


def _cut(run_dir: Path, before: set[str], mode: str) -> str:
    """What the kill interrupted, from what it left behind."""
    new = _entries(run_dir / "checkpoints") - before
    if any(name.endswith(".partial") for name in new):
        return "checkpoint write"
    if any(name.endswith(".trash") for name in new):
        return "old checkpoint removal"
    if (run_dir / "checkpoint.link.partial").is_symlink():
        return "pointer swap"
    if mode == "checkpoint" and any(name.isdigit() for name in new):
        return "just after a commit"
    return "no save in progress"


# -- the checks ---------------------------------------------------------------------------------------------
def _same(a: Any, b: Any) -> bool:
    """Equal, recursively through dicts and lists; tensors bit for bit (NaNs equal)."""
    if isinstance(a, torch.Tensor) or isinstance(b, torch.Tensor):
        if not (isinstance(a, torch.Tensor) and isinstance(b, torch.Tensor)):
            return False
        if a.shape != b.shape or a.dtype != b.dtype:
            return False
        if a.is_floating_point():
            return torch.equal(a.isnan(), b.isnan()) and torch.equal(a.nan_to_num(), b.nan_to_num())
        return torch.equal(a, b)
    if hasattr(a, "items") and hasattr(b, "items"):
        a, b = dict(a.items()), dict(b.items())
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, np.ndarray):
        return np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
    if isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b):
        return True
    return a == b


def _log_rows(run_dir: Path, name: str) -> dict[int, float]:
    """``step -> value`` of one CSV scalar (the last row of a step wins; a half-written line is skipped)."""
    rows: dict[int, float] = {}
    path = run_dir / "logs" / "scalars" / f"{name}.csv"
    for line in path.read_text().splitlines() if path.exists() else []:
        try:
            step, value = line.split(",")
            rows[int(step)] = float(value)
        except ValueError:
            continue
    return rows


def check(run_dir: Path, trial: Trial, floor: int) -> int:
    """Fills ``trial`` with the checks of ``run_dir``'s checkpoint; returns its env steps (or ``floor``)."""
    from omegaconf import OmegaConf
    from tensordict import TensorDict

    from torchrl_mega.training import (
        MissingCheckpointError,
        OptimizationSchedule,
        RunProgress,
        find_checkpoint,
        load_checkpoint,
        make_agent,
        make_eval_env,
        make_relabeler,
        make_replay,
        make_reward_fn,
        make_selector,
        restore_training_state,
    )

    committed = sorted((p for p in (run_dir / "checkpoints").glob("*") if p.name.isdigit()), reverse=True)
    try:
        path = find_checkpoint(run_dir)
    except MissingCheckpointError as err:
        if committed or floor > 0:
            trial.failures["checkpoint"] = str(err)
        else:
            trial.resumes_from = "none yet"
        return floor
    trial.resumes_from = path.name
    if committed and path != committed[0]:
        trial.failures["checkpoint"] = f"{path.name} found, {committed[0].name} is newer"
    raw = torch.load(path / "state.pt", weights_only=False, map_location="cpu")
    steps = int(raw["progress"]["env_steps"])
    trial.env_steps, trial.optim_steps = steps, int(raw["progress"]["optim_steps"])
    if steps < floor:
        trial.failures["checkpoint"] = f"went back to {steps} env steps from {floor}"

    # train.py's objects, restored as train.py restores them
    cfg = OmegaConf.create(raw["config"])
    reward_fn = make_reward_fn(cfg)
    env = make_eval_env(cfg)
    agent = make_agent(cfg, env)
    replay = make_replay(cfg, make_relabeler(cfg, reward_fn))
    selector = make_selector(cfg, replay=replay, agent=agent, reward_fn=reward_fn, env=env)
    schedule = OptimizationSchedule(cfg.train.optimize_every, cfg.train.min_buffer)
    progress = RunProgress()
    state = load_checkpoint(path, replay)
    restore_training_state(state, agent=agent, selector=selector, schedule=schedule, progress=progress)
    env.close()

    if not (_same(progress.state_dict(), raw["progress"]) and _same(schedule.state_dict(), raw["schedule"])):
        trial.failures["counters"] = "restored counters differ from the checkpoint's"
    stored, pending = len(replay), replay.writer.pending_transitions
    count = int(agent.normalizer.count)
    if not count == steps == stored + pending:
        trial.failures["counters"] = (
            f"normaliser {count}, env steps {steps}, stored + pending {stored + pending}"
        )
    if not _same(agent.state_dict(), raw["agent"]):
        trial.failures["weights"] = "restored agent differs from the checkpoint's"
    storage = path / "replay" / "storage"
    saved_len = json.loads((storage / "storage_metadata.json").read_text())["len"]
    saved = TensorDict.load_memmap(storage)[:saved_len]
    saved_pending = torch.load(path / "replay" / "writer" / "writer_pending.pt", weights_only=False)
    if stored != saved_len or not _same(replay[:].select(*saved.keys(True, True)).to_dict(), saved.to_dict()):
        trial.failures["buffer"] = f"restored buffer differs from the checkpoint's ({stored} vs {saved_len})"
    elif sum(td.shape[0] for td in saved_pending["pending"].values()) != pending:
        trial.failures["buffer"] = "pending transitions differ from the checkpoint's"

    optim_rows, size_rows = _log_rows(run_dir, "optim_steps"), _log_rows(run_dir, "buffer_size")
    missing = [s for s in range(LOG_EVERY, steps + 1, LOG_EVERY) if s not in optim_rows or s not in size_rows]
    if missing:
        trial.failures["logs"] = f"no log rows at env steps {missing[:3]}"
    elif (
        steps % LOG_EVERY == 0
        and steps
        and (optim_rows[steps], size_rows[steps]) != (trial.optim_steps, stored)
    ):
        trial.failures["logs"] = (
            f"rows at {steps}: {optim_rows[steps]:.0f} optim steps, buffer {size_rows[steps]:.0f}"
        )
    return steps


# -- the whole experiment -----------------------------------------------------------------------------------
def run_faults(
    kills: int,
    steps: int,
    *,
    seed: int = 0,
    max_delay: float = 12.0,
    workdir: str | Path | None = None,
    overrides: list[str] | None = None,
    timeout: float = 600.0,
) -> list[Trial]:
    """Runs the experiment (see the module's docstring); returns one :class:`Trial` per kill, then the
    final resume."""
    rng = random.Random(seed)
    workdir = Path(workdir or tempfile.mkdtemp(prefix="fault_injection_"))
    (workdir / "output").mkdir(parents=True, exist_ok=True)
    overrides = [*(overrides or []), f"seed={seed}"]
    torch.set_num_threads(1)
    trials: list[Trial] = []
    runs, fresh, floor = 0, True, 0
    run_dir = workdir / "run0"
    for index in range(kills + 1):
        final = index == kills
        trial = Trial(index + 1, "final" if final else ("checkpoint", "random")[index % 2])
        before = _entries(run_dir / "checkpoints")
        proc, out = _launch(run_dir, workdir, index, fresh, steps, overrides)
        try:
            if final:
                start = time.monotonic()
                proc.wait(timeout=timeout)
                trial.delay, ended = time.monotonic() - start, True
            else:
                trial.delay, ended = _kill(proc, run_dir / "checkpoints", trial.mode, rng, max_delay, before)
        finally:
            out.close()
        output = (workdir / "output" / f"{index:03d}.txt").read_text()
        trial.cut = "ran to the end" if ended else _cut(run_dir, before, trial.mode)
        if ended and proc.returncode != 0:
            error = [line for line in output.splitlines() if line.strip()][-1:] or ["no output"]
            trial.failures["checkpoint"] = f"train.py exited {proc.returncode}: {error[0]}"
        floor = check(run_dir, trial, floor)
        if ended and proc.returncode == 0 and trial.env_steps != steps:
            trial.failures["checkpoint"] = f"finished with a checkpoint of {trial.env_steps} env steps"
        trials.append(trial)
        print(_row(trial), flush=True)
        fresh = ended  # a finished run: the next trial starts a new one
        if fresh and not final:
            runs, floor = runs + 1, 0
            run_dir = workdir / f"run{runs}"
    return trials


def _row(t: Trial) -> str:
    marks = " | ".join("ok" if name not in t.failures else "FAIL" for name in CHECKS)
    cells = [str(t.index), t.mode, f"{t.delay:.2f}", t.cut, t.resumes_from, str(t.env_steps or "-")]
    cells.append(str(t.optim_steps if t.optim_steps is not None else "-"))
    return f"| {' | '.join(cells)} | {marks} |"


def format_table(trials: list[Trial]) -> str:
    header = (
        "| # | kill | after s | cut | resumes from | env steps | optim steps | " + " | ".join(CHECKS) + " |"
    )
    lines = [header, "|" + "---|" * (7 + len(CHECKS)), *(_row(t) for t in trials)]
    kills = [t for t in trials if t.mode != "final"]
    inside = sum(t.cut in ("checkpoint write", "old checkpoint removal", "pointer swap") for t in kills)
    after = sum(t.cut == "just after a commit" for t in kills)
    failed = [t for t in trials if not t.ok]
    lines.append("")
    lines.append(
        f"{len(kills)} kills: {inside} inside a save (writing, pointer swap or removing an old one), {after} "
        f"just after a commit; {len(failed)} trials with a failed check"
    )
    for t in failed:
        lines.extend(f"  trial {t.index} {name}: {why}" for name, why in t.failures.items())
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kills", type=int, default=24)
    parser.add_argument("--steps", type=int, default=4000, help="env steps of each run")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--max-delay", type=float, default=12.0, help="latest random kill, s after start")
    parser.add_argument("--workdir", help="where the runs go (default: a new temporary directory)")
    parser.add_argument("overrides", nargs="*", help="more train.py overrides, after --")
    args = parser.parse_args(argv)
    trials = run_faults(
        args.kills,
        args.steps,
        seed=args.seed,
        max_delay=args.max_delay,
        workdir=args.workdir,
        overrides=args.overrides,
    )
    print()
    print(format_table(trials))
    return 0 if all(t.ok for t in trials) else 1


if __name__ == "__main__":
    sys.exit(main())
