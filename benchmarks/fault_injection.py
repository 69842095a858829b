"""Kill -9 a short train.py run again and again, resume it each time, and check every resume against an
uninterrupted run of the same seed.

    python benchmarks/fault_injection.py [--kills 24] [--steps 600] [--seed 0] [--max-delay 3] \
        [--modes random,checkpoint,rename,fsync,unlink] [--workdir DIR] [-- more train.py overrides]

A tiny PointMaze / MEGA run (``TINY``: a checkpoint every 200 env steps, i.e. at episode boundaries) is first
run once without a fault: the reference. Then the same run is started and killed; every later trial resumes
it with ``train.py resume=<run dir>`` and kills that too. The kills cycle through ``--modes``:

* ``random``: SIGKILL 0 to ``--max-delay`` s after the process logged its first row, i.e. in training;
* ``checkpoint``: SIGKILL 0 to 120 ms after a checkpoint's ``.partial`` directory appears (inside the save);
* ``rename``, ``fsync``, ``unlink``: ``strace -f -e inject=<syscall>:signal=SIGKILL:when=N``, a SIGKILL at
  the Nth such system call of the process. N comes from the process's own calls: the same command is first
  run to its end on a copy of the run directory under strace (the probe), and one of its calls on the run's
  files (for ``unlink``, on its checkpoints) is drawn: the kill lands exactly at a commit rename, a pointer
  swap, a log truncation, a sync or a removal. Where the probe made no such call, the kill falls back to a
  moment inside the next save, as ``checkpoint``.

Trials go on until ``--kills`` kills have landed (a process that ends first does not count; at most twice
as many trials), then a last one runs to the end.

After each kill the run directory is checked:

* checkpoint: one is found unless none was ever committed, it is the newest committed one, and it is never
  older than the one found after the previous kill;
* counters, weights, buffer: loaded into train.py's own objects, they equal what the checkpoint's files hold,
  and normaliser count == env steps == stored + pending transitions; the checkpoint's env steps, optimisation
  steps and episodes equal the reference's at that step (checkpoints fall on episode boundaries, so a resumed
  run makes exactly the reference's steps);
* logs: every CSV holds each step once, and up to the checkpoint's step exactly the reference's steps (no
  duplicate, no gap), with the reference's optimisation-step counts and buffer sizes.

A run that ends (finishes or the last trial, which runs to the end without a kill) is compared with the
reference as a whole: the same counters and, in every CSV, the same steps. The next trial starts a new run.
Exits 1 if any check fails, 2 if a mode needs strace and it is not installed.
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import random
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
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
# the system calls each strace mode counts and kills at (glibc may use either of a pair)
SYSCALLS = {"rename": ("rename", "renameat", "renameat2"), "fsync": ("fsync", "fdatasync"),
            "unlink": ("unlink", "unlinkat")}  # fmt: skip
MODES = ("random", "checkpoint", *SYSCALLS)
_TRACE_LINE = re.compile(r"^(\d+) +(\w+)\((.*)")


@dataclass
class Reference:
    """The uninterrupted run: its counters at each checkpoint and at the end, and its CSV steps."""

    run_dir: Path
    final: tuple[int, int, int]  # env steps, optimisation steps, episodes at the end
    rows: dict[str, list[int]]  # CSV name -> its steps
    values: dict[str, dict[int, float]]  # optim_steps.csv and buffer_size.csv: step -> value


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
    syscall: str = ""  # strace modes: the call it was killed at
    n: int = 0

    @property
    def ok(self) -> bool:
        return not self.failures


# -- one trial ----------------------------------------------------------------------------------------------
def _launch(
    run_dir: Path,
    workdir: Path,
    index: int,
    fresh: bool,
    steps: int,
    overrides: list[str],
    strace: list[str] | None = None,
    tag: str = "",
):
    """Starts train.py (under ``strace`` and its arguments, if given); returns ``(process, output file)``."""
    args = [*TINY, f"train.total_steps={steps}", *overrides, f"hydra.run.dir={run_dir}"]
    if not fresh:  # a resume takes the run's own config; its hydra files go elsewhere
        args = [
            f"resume={run_dir}",
            f"hydra.run.dir={workdir / 'hydra' / f'{tag}{index}'}",
            "torch_threads=1",
        ]
    out = open(workdir / "output" / f"{index:03d}{tag}.txt", "w")  # noqa: SIM115 - closed by the caller
    # (no .pyc writes: their renames would count as the run's)
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "HYDRA_FULL_ERROR": "0", "PYTHONDONTWRITEBYTECODE": "1"}
    env.setdefault("OMP_NUM_THREADS", "1")
    command = [sys.executable, str(ROOT / "train.py"), *args]
    proc = subprocess.Popen([*(strace or []), *command], cwd=workdir, env=env, stdout=out, stderr=out)
    return proc, out


def _strace(trace: Path, names: tuple[str, ...], inject: int | None = None) -> list[str]:
    """strace's command line: trace ``names`` into ``trace`` (file descriptors shown with their paths), and
    SIGKILL at the ``inject``-th one. (Not ``--seccomp-bpf``: with it, strace does not count every call for
    ``when=``.)"""
    calls = ",".join(names)
    args = ["strace", "-f", "-qq", "-y", "-o", str(trace), "-e", f"trace={calls}"]
    if inject is not None:
        args += ["-e", f"inject={calls}:signal=SIGKILL:when={inject}"]
    return [*args, "--"]


def _main_calls(trace: Path) -> list[tuple[str, str]]:
    """The calls of the traced process's main thread (its first pid), in order: ``(name, arguments)``."""
    calls, main = [], None
    for line in trace.read_text().splitlines() if trace.exists() else []:
        match = _TRACE_LINE.match(line)
        if match is None or "resumed>" in line:
            continue
        main = main or match.group(1)
        if match.group(1) == main:
            calls.append((match.group(2), match.group(3)))
    return calls


def _aim(
    launch: Callable[..., tuple[subprocess.Popen, Any]],
    run_dir: Path,
    workdir: Path,
    mode: str,
    rng: random.Random,
) -> tuple[str, int] | None:
    """Where a strace trial kills: the trial's process (``launch(run dir, strace=, tag=)``) is first run to
    its end on a copy of the run directory (the probe), traced; one of its ``mode`` calls on the run's own
    files is drawn (for ``unlink``, on its checkpoints) and returned as ``(system call, N)``: the Nth such
    call of a process that starts from the same state is that one. ``None`` if the probe made none."""
    probe = workdir / "probe" / run_dir.name
    shutil.rmtree(probe.parent, ignore_errors=True)
    probe.parent.mkdir(parents=True)
    if run_dir.exists():  # (a fresh start may find what a run killed before its first checkpoint left)
        shutil.copytree(run_dir, probe, symlinks=True)
    trace = workdir / "traces" / f"{probe.name}.probe.trace"
    proc, out = launch(probe, strace=_strace(trace, SYSCALLS[mode]), tag="probe")
    try:
        proc.wait()
    finally:
        out.close()
        shutil.rmtree(probe.parent, ignore_errors=True)
    aimed = f"{probe}/checkpoints" if mode == "unlink" else str(probe)
    seen: Counter = Counter()
    targets = []
    for name, arguments in _main_calls(trace):
        seen[name] += 1
        if aimed in arguments:
            targets.append((name, seen[name]))
    return rng.choice(targets) if targets else None


def _injected(trace: Path, workdir: Path) -> str:
    """The call strace killed the process at (the main thread's last), as ``name(paths in the work
    directory)``."""
    lines = trace.read_text().splitlines() if trace.exists() else []
    main = next((m.group(1) for line in lines if (m := _TRACE_LINE.match(line))), None)
    for line in reversed(lines):
        if (match := _TRACE_LINE.match(line)) and match.group(1) == main and "resumed>" not in line:
            paths = re.findall(r'"([^"]*)"', match.group(3))
            shown = [re.sub(r"^run\d+/", "", p.replace(str(workdir) + "/", "")) for p in paths]
            return f"{match.group(2)}({', '.join(shown) or 'fd'})"
    return ""


def _entries(root: Path) -> set[str]:
    try:
        return {entry.name for entry in os.scandir(root)}
    except FileNotFoundError:
        return set()


def _kill(
    proc: subprocess.Popen, root: Path, mode: str, rng: random.Random, max_delay: float, seen: set[str]
) -> tuple[float, bool]:
    """SIGKILLs ``proc`` at the trial's moment (``root``: the run's checkpoints directory); returns
    ``(s after the start, whether it ended first)``."""
    start = time.monotonic()
    if mode == "random":  # in training: after the process's first log row
        scalars = root.parent / "logs" / "scalars"
        first = _latest_row_time(scalars)
        while proc.poll() is None and _latest_row_time(scalars) <= first:
            time.sleep(0.005)
        deadline = time.monotonic() + rng.uniform(0.0, max_delay)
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


def _latest_row_time(scalars: Path) -> float:
    """When a CSV under ``scalars`` was last written (0 if none was)."""
    try:
        return max((entry.stat().st_mtime for entry in os.scandir(scalars)), default=0.0)
    except FileNotFoundError:
        return 0.0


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


def _log_rows(run_dir: Path, name: str) -> list[tuple[int, float]]:
    """``(step, value)`` of every complete row of one CSV scalar, in file order (duplicates kept)."""
    rows = []
    path = run_dir / "logs" / "scalars" / f"{name}.csv"
    text = path.read_text() if path.exists() else ""
    for line in text.splitlines(keepends=True):
        try:
            step, value = line.rstrip("\n").split(",")
            rows.append((int(step), float(value)))
        except ValueError:
            continue
    return rows


def _all_rows(run_dir: Path) -> dict[str, list[int]]:
    """CSV name -> its steps, in file order."""
    scalars = run_dir / "logs" / "scalars"
    names = sorted(p.stem for p in scalars.glob("*.csv")) if scalars.is_dir() else []
    return {name: [step for step, _ in _log_rows(run_dir, name)] for name in names}


# scalars train.py logs at every log step (once it optimises) or evaluation, whatever happened since the last
# row (intrinsic_success_last10: once an episode has ended, its window being in the checkpoint); the others
# (the selector's statistics of the goals it chose) only when there is something to average, which differs
# after a resume, whose envs restart
EVERY_ROW = (
    "optim_steps",
    "buffer_size",
    "desired_goal_coverage",
    "env_steps_per_s",
    "test_success",
    "intrinsic_success_last10",
)


def _compare_rows(run_dir: Path, reference: Reference, upto: int | None) -> str | None:
    """Every CSV holds each step once, and only steps the reference logged at; the scalars of
    :data:`EVERY_ROW` and the losses hold exactly the reference's steps up to ``upto`` (all, for ``None``):
    no duplicate, no gap."""
    rows = _all_rows(run_dir)
    logged = {step for steps in reference.rows.values() for step in steps}
    for name in sorted(set(rows) | set(reference.rows)):
        steps = rows.get(name, [])
        duplicates = sorted(s for s, n in Counter(steps).items() if n > 1)
        if duplicates:
            return f"{name}.csv: steps {duplicates[:3]} logged twice"
        if steps != sorted(steps):
            return f"{name}.csv: rows out of order"
        ours = [s for s in steps if upto is None or s <= upto]
        if stray := sorted(set(ours) - logged):
            return f"{name}.csv: rows at steps {stray[:3]}, where the reference logged nothing"
        theirs = [s for s in reference.rows.get(name, []) if upto is None or s <= upto]
        if (name in EVERY_ROW or name.startswith("loss_")) and ours != theirs:
            gaps, extra = sorted(set(theirs) - set(ours)), sorted(set(ours) - set(theirs))
            return f"{name}.csv: missing steps {gaps[:3]}, extra steps {extra[:3]} (against the reference)"
    for name, values in reference.values.items():
        ours = dict(_log_rows(run_dir, name))
        bad = [s for s, v in values.items() if (upto is None or s <= upto) and ours.get(s) != v]
        if bad:
            return (
                f"{name}.csv at step {bad[0]}: {ours.get(bad[0])} instead of the reference's {values[bad[0]]}"
            )
    return None


def check(run_dir: Path, trial: Trial, floor: int, reference: Reference | None = None) -> int:
    """Fills ``trial`` with the checks of ``run_dir``'s checkpoint (against ``reference``, the uninterrupted
    run, if given); returns its env steps (or ``floor``)."""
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

    if reference is not None:
        counters = (steps, trial.optim_steps, int(raw["progress"]["episodes"]))
        expected = reference.values["optim_steps"].get(steps)
        if steps == reference.final[0] and counters != reference.final:
            trial.failures["counters"] = f"ended with {counters}, the reference with {reference.final}"
        elif expected is not None and trial.optim_steps != expected:
            trial.failures["counters"] = (
                f"{trial.optim_steps} optim steps at env step {steps}, the reference {expected:.0f}"
            )
        if problem := _compare_rows(run_dir, reference, upto=steps):
            trial.failures["logs"] = problem
    return steps


# -- the whole experiment -----------------------------------------------------------------------------------
def reference_run(workdir: Path, steps: int, overrides: list[str]) -> Reference:
    """The run without a fault."""
    run_dir = workdir / "reference"
    proc, out = _launch(run_dir, workdir, 999, True, steps, overrides)
    try:
        proc.wait()
    finally:
        out.close()
    if proc.returncode != 0:
        raise RuntimeError(
            f"the reference run failed: {(workdir / 'output' / '999.txt').read_text()[-2000:]}"
        )
    return reference_of(run_dir)


def reference_of(run_dir: Path) -> Reference:
    """What a finished run holds, as a :class:`Reference`."""
    state = torch.load(run_dir / "checkpoint" / "state.pt", weights_only=False, map_location="cpu")
    progress = state["progress"]
    return Reference(
        run_dir,
        (int(progress["env_steps"]), int(progress["optim_steps"]), int(progress["episodes"])),
        _all_rows(run_dir),
        {name: dict(_log_rows(run_dir, name)) for name in ("optim_steps", "buffer_size")},
    )


def run_faults(
    kills: int,
    steps: int,
    *,
    seed: int = 0,
    max_delay: float = 3.0,
    modes: tuple[str, ...] = ("checkpoint", "random"),
    workdir: str | Path | None = None,
    overrides: list[str] | None = None,
    timeout: float = 600.0,
) -> list[Trial]:
    """Runs the experiment (see the module's docstring) until ``kills`` kills have landed (a process that
    ends before its kill does not count; at most ``2 * kills`` trials); returns one :class:`Trial` per
    trial, then the final resume."""
    rng = random.Random(seed)
    workdir = Path(workdir or tempfile.mkdtemp(prefix="fault_injection_"))
    (workdir / "output").mkdir(parents=True, exist_ok=True)
    (workdir / "traces").mkdir(exist_ok=True)
    overrides = [*(overrides or []), f"seed={seed}"]
    torch.set_num_threads(1)
    reference = reference_run(workdir, steps, overrides)
    trials: list[Trial] = []
    runs, fresh, floor, landed, index = 0, True, 0, 0, 0
    run_dir = workdir / "run0"
    while True:
        final = landed >= kills or index >= 2 * kills
        trial = Trial(index + 1, "final" if final else modes[index % len(modes)])
        before = _entries(run_dir / "checkpoints")
        strace, trace = None, workdir / "traces" / f"{index:03d}.trace"
        if trial.mode in SYSCALLS:
            launch = functools.partial(
                _launch, workdir=workdir, index=index, fresh=fresh, steps=steps, overrides=overrides
            )
            aim = _aim(launch, run_dir, workdir, trial.mode, rng)
            if aim is not None:
                trial.syscall, trial.n = aim
                strace = _strace(trace, (trial.syscall,), inject=trial.n)
        proc, out = _launch(run_dir, workdir, index, fresh, steps, overrides, strace)
        start = time.monotonic()
        try:
            if final or strace is not None:
                proc.wait(timeout=timeout)
                ended = proc.returncode not in (
                    -signal.SIGKILL,
                    128 + signal.SIGKILL,
                )  # (strace passes it on)
                trial.delay = time.monotonic() - start
            else:
                trial.delay, ended = _kill(proc, run_dir / "checkpoints", trial.mode, rng, max_delay, before)
        finally:
            out.close()
        output = (workdir / "output" / f"{index:03d}.txt").read_text()
        if strace is not None and not ended:
            trial.cut = f"{_injected(trace, workdir)} #{trial.n}"
        else:
            trial.cut = "ran to the end" if ended else _cut(run_dir, before, trial.mode)
        if ended and proc.returncode != 0:
            error = [line for line in output.splitlines() if line.strip()][-1:] or ["no output"]
            trial.failures["checkpoint"] = f"train.py exited {proc.returncode}: {error[0]}"
        floor = check(run_dir, trial, floor, reference)
        if ended and proc.returncode == 0:
            if trial.env_steps != steps:
                trial.failures["checkpoint"] = f"finished with a checkpoint of {trial.env_steps} env steps"
            elif problem := _compare_rows(run_dir, reference, upto=None):  # the whole run, as the reference
                trial.failures["logs"] = problem
        trials.append(trial)
        print(_row(trial), flush=True)
        if final:
            return trials
        landed += not ended
        index += 1
        # a finished run: the next trial starts a new one; one killed before its first checkpoint starts again
        fresh = ended or trial.resumes_from == "none yet"
        if ended:
            runs, floor = runs + 1, 0
            run_dir = workdir / f"run{runs}"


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
    kills = [t for t in trials if t.mode != "final" and t.cut != "ran to the end"]
    inside = sum(t.cut in ("checkpoint write", "old checkpoint removal", "pointer swap") for t in kills)
    after = sum(t.cut == "just after a commit" for t in kills)
    injected = Counter(t.mode for t in kills if t.mode in SYSCALLS and t.syscall)  # (not: no call to aim at)
    failed = [t for t in trials if not t.ok]
    lines.append("")
    lines.append(
        f"{len(kills)} kills: {inside} inside a save (writing, pointer swap or removing an old one), {after} "
        f"just after a commit, {sum(injected.values())} injected by strace at a system call "
        f"({', '.join(f'{n} {mode}' for mode, n in sorted(injected.items())) or 'none'}); "
        f"{len(failed)} trials with a failed check"
    )
    for t in failed:
        lines.extend(f"  trial {t.index} {name}: {why}" for name, why in t.failures.items())
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kills", type=int, default=24)
    parser.add_argument("--steps", type=int, default=600, help="env steps of each run")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--max-delay", type=float, default=3.0, help="latest random kill, s after the first log row"
    )
    parser.add_argument(
        "--modes", default=",".join(MODES), help=f"kills to cycle through, of {', '.join(MODES)}"
    )
    parser.add_argument("--workdir", help="where the runs go (default: a new temporary directory)")
    parser.add_argument("overrides", nargs="*", help="more train.py overrides, after --")
    args = parser.parse_args(argv)
    modes = tuple(m for m in args.modes.split(",") if m)
    if unknown := [m for m in modes if m not in MODES]:
        parser.error(f"--modes: unknown {unknown}; choose from {', '.join(MODES)}")
    if any(m in SYSCALLS for m in modes) and shutil.which("strace") is None:
        print(
            "error: strace is not installed; the rename / fsync / unlink modes inject their kills with it: "
            "install it (apt-get install -y strace) or leave them out (--modes random,checkpoint)",
            file=sys.stderr,
        )
        return 2
    trials = run_faults(
        args.kills,
        args.steps,
        seed=args.seed,
        max_delay=args.max_delay,
        modes=modes,
        workdir=args.workdir,
        overrides=args.overrides,
    )
    print()
    print(format_table(trials))
    return 0 if all(t.ok for t in trials) else 1


if __name__ == "__main__":
    sys.exit(main())
