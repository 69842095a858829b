"""The campaign runner: every unfinished run of a campaign, through a Hydra launcher, until none is left.

Each pass reads every run's state from its directory (:mod:`.state`), then hands the runs still to do, in
priority order, to the configured Hydra launcher as one batch of jobs (``launch(job_overrides,
initial_job_idx)``, what ``train.py -m`` does after its sweeper has expanded the overrides): joblib's
``n_jobs`` at once here, a SLURM job array under ``hydra/launcher=slurm``. A job is ``train.py``'s ``main``
(:func:`.job.run_train`) in ``<runs dir>/<run>``: ``resume=<run dir>`` where the directory holds an intact
checkpoint, else a fresh start there. What the runner adds to Hydra is only that choice, a lock that refuses
a second runner on the same campaign (each run directory has its own, ``RunGuard``'s), the results copy
(:mod:`.results`) and another pass after the launch: runs whose jobs were killed are launched again (at most
``attempts`` times per runner), runs another process still holds are waited for. With a time limit
(``--hours``, :mod:`.timelimit`) each launch holds at most one job per core, and the runner plans again
whenever a job ends.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

from hydra import initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.plugins import Plugins
from hydra.types import HydraContext, RunMode

from torchrl_mega.campaign.job import RUNNER_ENV, STOP_FILE, run_train
from torchrl_mega.campaign.results import ResultsSync
from torchrl_mega.campaign.spec import Campaign, CampaignError, RunSpec
from torchrl_mega.campaign.state import (
    FAILED,
    FAILURE_FILE,
    FINISHED,
    LOST,
    QUEUED,
    RESUMABLE,
    RUN_FILE,
    RUNNING,
    SOLVED,
    RunState,
    campaign_states,
    format_changes,
    has_checkpoint,
    spec_changes,
)
from torchrl_mega.campaign.timelimit import TimeLimit, estimate_seconds, format_hours, plan_runs
from torchrl_mega.training import ConfigError, compose_config, validate_config
from torchrl_mega.training.checkpoint import DamagedCheckpointError, MissingCheckpointError, find_checkpoint
from torchrl_mega.training.cli import check_overrides
from torchrl_mega.training.guard import acquire_lock, lock_holder
from torchrl_mega.training.progress import SUMMARY_FILE
from torchrl_mega.training.setup import CONF_DIR

__all__ = ["CAMPAIGN_LOG", "campaign_runner_pid", "launcher_overrides", "run_campaign"]

CAMPAIGN_LOG = "campaign.log"  # one line per launch, start and end of a runner
TODO = (QUEUED, RESUMABLE, LOST, FAILED)


def _quote(path: Path) -> str:
    return "'" + str(path).replace("\\", "\\\\").replace("'", "\\'") + "'"


def launcher_overrides(launcher: str, jobs: int, extra: Sequence[str] = ()) -> list[str]:
    """The Hydra overrides that choose and size the launcher: ``joblib`` (``jobs`` at once), ``slurm``
    (``conf/hydra/launcher/slurm.yaml``, one job array) or ``basic`` (one job at a time, in this process);
    ``extra`` are ``hydra.launcher.<field>=...`` settings."""
    bad = [o for o in extra if not o.lstrip("+").startswith("hydra.")]
    if bad:
        raise CampaignError(
            f"{bad[0]}: only hydra.* settings may follow the campaign (the runs' settings are in its file)"
        )
    if launcher == "joblib":
        return ["hydra/launcher=joblib", f"hydra.launcher.n_jobs={jobs}", *extra]
    if launcher in ("slurm", "basic"):
        return [f"hydra/launcher={launcher}", *extra]
    raise CampaignError(f"--launcher={launcher}: choose joblib, slurm or basic")


def campaign_runner_pid(runs_dir: Path) -> int | None:
    """The pid of the runner that holds the campaign's lock, or ``None``."""
    return lock_holder(Path(runs_dir))


def _lock(campaign: Campaign, runs_dir: Path) -> int | None:
    try:
        return acquire_lock(runs_dir)
    except ConfigError as err:
        pid = lock_holder(runs_dir)
        if pid is None:  # not held: the lock file could not be written
            raise CampaignError(f"{err}; {_RUNS_FIX}") from None
        raise CampaignError(
            f"campaign {campaign.name} is already being run (runner pid {pid or '?'}, runs in {runs_dir}): "
            f"one runner per campaign; see python -m torchrl_mega.campaign {campaign.name} status"
        ) from None


_RUNS_FIX = "make it writable, free some space or choose another with --runs-dir"
_RESULTS_FIX = "make it writable, free some space or choose another with --results-dir"


def writable_dir(path: Path, what: str, fix: str) -> list[Path]:
    """Raises a one-line :class:`CampaignError` unless ``path`` is (or can be made) a folder that takes a
    few KiB (a full disk refuses them); returns the folders it created."""
    created = [p for p in (path, *path.parents) if not p.exists()]
    try:
        if path.exists() and not path.is_dir():
            raise CampaignError(f"the {what} {path} is a file, not a folder: {fix}")
        path.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=path) as fh:
            fh.write(b"\0" * 4096)
            fh.flush()
            os.fsync(fh.fileno())
    except OSError as err:
        _remove_empty(created)
        raise CampaignError(f"cannot write to the {what} {path} ({err.strerror or err}): {fix}") from None
    return created


def _remove_empty(folders: list[Path]) -> None:
    for folder in folders:  # (deepest first)
        with contextlib.suppress(OSError):
            folder.rmdir()


def _check(spec: RunSpec) -> Any:
    """The run's composed config, checked; a bad override is one line (with the setting meant, where
    train.py's own check names it)."""
    try:
        cfg = compose_config(*spec.overrides)
    except Exception as err:  # Hydra's composition errors: a bad override or group option
        message = check_overrides(list(spec.overrides), CONF_DIR) or str(err).splitlines()[0]
        raise CampaignError(f"run {spec.name}: {message}") from None
    try:
        validate_config(cfg)
    except ConfigError as err:
        raise CampaignError(f"run {spec.name}: {err}") from None
    return cfg


def _set_aside(run_dir: Path) -> Path:
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    aside = run_dir.with_name(f"{run_dir.name}.lost-{stamp}")
    os.replace(run_dir, aside)
    return aside


def _job(spec: RunSpec, run_dir: Path, say: Callable[[str], None]) -> tuple[list[str], str]:
    """``(job overrides, "start" or "resume")``: resume from an intact checkpoint, else start afresh."""
    common = [*spec.overrides, f"hydra.sweep.subdir={spec.name}"]
    if run_dir.is_dir() and has_checkpoint(run_dir):
        try:
            find_checkpoint(run_dir)
            # (hydra.output_subdir=null: .hydra/ keeps the config the run was started with)
            return [*common, f"resume={_quote(run_dir)}", "hydra.output_subdir=null"], "resume"
        except DamagedCheckpointError as err:
            aside = _set_aside(run_dir)
            say(f"{spec.name}: lost ({err}); kept as {aside}; restarting it from scratch")
        except MissingCheckpointError:
            pass
    return common, "start"


def _launch(job_overrides: list[list[str]], overrides: list[str], runs_dir: Path) -> list[object]:
    """One launch of the configured Hydra launcher, as Hydra's own multirun sets it up."""
    from hydra._internal.callbacks import Callbacks  # (what Hydra.multirun passes its launcher)

    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3", job_name="train"):
        hydra = GlobalHydra.instance().hydra
        cfg = hydra.compose_config(
            "config", overrides=[*overrides, f"hydra.sweep.dir={_quote(runs_dir)}"], run_mode=RunMode.MULTIRUN
        )
        HydraConfig.instance().set_config(cfg)
        launcher = Plugins.instance().instantiate_launcher(
            hydra_context=HydraContext(config_loader=hydra.config_loader, callbacks=Callbacks(cfg)),
            task_function=run_train,
            config=cfg,
        )
        return list(launcher.launch(job_overrides, initial_job_idx=0))


def _launcher_cores(launcher: Sequence[str]) -> int:
    """The jobs a launcher runs at once: joblib's ``n_jobs`` (its last setting), 1 for the others."""
    cores = 1
    for override in launcher:
        key, _, value = override.lstrip("+").partition("=")
        if key == "hydra.launcher.n_jobs":
            try:
                cores = int(value)
            except ValueError:
                raise CampaignError(f"{override}: n_jobs must be an integer") from None
    return max(cores, 1)


def _with_threads(overrides: list[str], threads: int) -> list[str]:
    kept = [o for o in overrides if o.lstrip("+").partition("=")[0] != "torch_threads"]
    return [*kept, f"torch_threads={threads}"]


def _ended_since(run_dir: Path, since: float) -> bool:
    """Whether the run's job wrote its end (a summary or a failure) after ``since`` (``time.time()``)."""
    for name in (SUMMARY_FILE, FAILURE_FILE):
        try:
            if (run_dir / name).stat().st_mtime >= since:
                return True
        except OSError:
            continue
    return False


class JobStopper:
    """Sends SIGTERM (checkpoint and exit) to the job that holds a run directory's lock, once per launch.

    Once: a job stopping after its current step is not signalled twice (a second SIGTERM stops it at once,
    without a checkpoint). Per launch: joblib's workers outlive a launch, so a run resumed in the worker
    that was signalled to checkpoint it has the same directory and pid, and must be signalled again.
    """

    def __init__(self) -> None:
        self._sent: set[tuple[Path, int]] = set()

    def __call__(self, run_dir: Path) -> None:
        if (pid := lock_holder(run_dir)) and pid != os.getpid() and (run_dir, pid) not in self._sent:
            self._sent.add((run_dir, pid))
            os.kill(pid, signal.SIGTERM)

    def new_launch(self) -> None:
        self._sent.clear()


def run_campaign(
    campaign: Campaign,
    runs_dir: str | Path,
    results_dir: str | Path,
    *,
    launcher: Sequence[str] = ("hydra/launcher=joblib",),
    sync_every: float = 60.0,
    poll: float = 30.0,
    attempts: int = 3,
    hours: float | None = None,
    say: Callable[[str], None] = print,
) -> int:
    """Runs every unfinished run of ``campaign`` until each is finished, solved or has failed, or until a
    time limit; returns 0 when all are done or the time limit ended the runner, 1 when some failed (their
    state and last line: ``status``), 130 / 143 when stopped by SIGINT / SIGTERM (the jobs checkpoint
    first).

    With ``hours``, the runner starts only runs that its estimates say end before the limit, on one core
    each (``torch_threads=1``), as many at once as the joblib launcher's ``n_jobs`` (the cores); cores no
    such run can use go to the runs that run (``torch_threads=2`` for a run alone on two cores); at the
    limit every job checkpoints and the results are copied (see :mod:`.timelimit`). Whenever a job ends, or
    a job that cannot end in time shares the cores with others, the runner checkpoints the jobs and plans
    again.

    Args:
        campaign: from :func:`~torchrl_mega.campaign.load_campaign`.
        runs_dir: where the run directories go (checkpoints: outside the repository).
        results_dir: where each run's small artefacts are copied (``results/<campaign>`` in the repository).
        launcher: Hydra overrides choosing the launcher (:func:`launcher_overrides`).
        sync_every: seconds between results copies while jobs run.
        poll: seconds between looks at runs another process holds (and, with ``hours``, at the jobs).
        attempts: launches per run per runner (a job killed with SIGKILL is launched again).
        hours: the time limit, in hours from now (``None``: none).
        say: where progress lines go.

    Raises:
        CampaignError: another runner holds the campaign, or a run's overrides are bad (nothing launched).
    """
    runs_dir, results_dir = Path(runs_dir).expanduser().resolve(), Path(results_dir).expanduser().resolve()
    limit = None
    if hours is not None:
        if any(
            o.lstrip("+") != "hydra/launcher=joblib" and o.startswith(("hydra/launcher=", "+hydra/launcher="))
            for o in launcher
        ):
            raise CampaignError("--hours needs the joblib launcher (it shares this machine's cores)")
        try:
            limit = TimeLimit(hours)
        except ValueError as err:
            raise CampaignError(str(err)) from None
    cores = _launcher_cores(launcher)
    log_path = runs_dir / CAMPAIGN_LOG

    def note(line: str) -> None:
        say(line)
        try:
            with open(log_path, "a") as fh:
                fh.write(f"{datetime.now().isoformat(timespec='seconds')} {line}\n")
        except OSError:  # a full runs disk: the line is still on the terminal
            pass

    stop: list[int] = []
    timed_out = threading.Event()
    launched: list[Path] = []
    yielded: set[str] = set()  # runs the runner checkpointed to plan again (not a stop, not an attempt)
    launching = threading.Event()

    terminate = JobStopper()

    def keep_terminating() -> None:  # a job that took its run's lock after the signal is stopped too
        while launching.is_set():
            for run_dir in launched:
                terminate(run_dir)
            time.sleep(0.5)

    terminating: list[threading.Thread] = []

    def stop_jobs(signum: int) -> None:
        with contextlib.suppress(OSError):  # jobs the launcher has not started yet skip
            (runs_dir / STOP_FILE).write_text(f"{signum}\n")
        for run_dir in launched:
            terminate(run_dir)
        if not terminating:
            terminating.append(threading.Thread(target=keep_terminating, daemon=True))
            terminating[0].start()

    def on_signal(signum: int, frame: object) -> None:
        stop_jobs(signum)
        stop.append(signum)

    configs: dict[str, Any] = {}

    def total_steps(spec: RunSpec) -> int:
        if spec.name not in configs:
            configs[spec.name] = _check(spec)
        return int(configs[spec.name].train.total_steps)

    def estimates(states: list[RunState], names: set[str]) -> list[tuple[str, float | None]]:
        # (a lost or never-checkpointed run starts again from env step 0)
        done = {s.spec.name: (s.env_steps or 0) if s.state in (RESUMABLE, RUNNING) else 0 for s in states}
        return [
            (
                s.spec.name,
                estimate_seconds(campaign, s.spec, done[s.spec.name], total_steps(s.spec), runs_dir),
            )
            for s in states
            if s.spec.name in names
        ]

    def watch(batch: dict[str, int], since: float) -> None:
        """With a time limit: stops the jobs at the limit; plans again when a job ends or cannot end in
        time beside others (checkpointing the jobs, so that the launch returns)."""
        seen: set[str] = set()
        look = max(min(poll, 10.0), 0.2)
        while launching.is_set():
            if limit.expired():
                timed_out.set()
                stop_jobs(signal.SIGTERM)
                return
            states = campaign_states(campaign, runs_dir, results_dir)
            held = {s.spec.name for s in states if s.spec.name in batch and s.state == RUNNING}
            seen |= held
            ended = [n for n in batch if n not in held and (n in seen or _ended_since(runs_dir / n, since))]
            running = [n for n in batch if n in held]
            if running and (ended or len(running) > 1):
                # (runs checked at the pass: composing here would race the launch's Hydra instance)
                waiting = {
                    s.spec.name
                    for s in states
                    if s.state in TODO and s.spec.name not in batch and s.spec.name in configs
                }
                todo = estimates(states, set(running) | waiting)
                late = [n for n, seconds in todo if n in running and not limit.fits(seconds, batch[n])]
                if ended or late:
                    plan = plan_runs(todo, cores, limit)
                    if plan != {n: batch[n] for n in running}:
                        why = (
                            f"{', '.join(ended)} ended" if ended else f"{', '.join(late)} cannot end in time"
                        )
                        note(f"{why}: checkpointing {', '.join(running)} to plan again")
                        yielded.update(running)
                        for n in running:
                            terminate(runs_dir / n)
                        return
            time.sleep(look)

    os.environ[RUNNER_ENV] = str(os.getpid())  # (its launcher's workers end with it: .job)
    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    lock: int | None = None
    tried: dict[str, int] = {}
    told: set[str] = set()  # finished runs whose changed settings the runner has reported
    failed = False
    try:
        # every run still to do is checked before anything is written (a bad override: one line, nothing)
        for s in campaign_states(campaign, runs_dir, results_dir):
            if s.state in TODO and not stop:
                total_steps(s.spec)
        if stop:
            say(f"stopped (signal {stop[0]}) before the runner started: nothing was written")
            return 128 + stop[0]
        created = writable_dir(results_dir, "results folder", _RESULTS_FIX)
        try:
            writable_dir(runs_dir, "runs directory", _RUNS_FIX)
        except CampaignError:
            _remove_empty(created)  # (nothing is left written)
            raise
        lock = _lock(campaign, runs_dir)
        # (under the campaign's lock: an earlier runner's stop)
        (runs_dir / STOP_FILE).unlink(missing_ok=True)
        before = {s.spec.name for s in campaign_states(campaign, runs_dir, results_dir) if s.done}
        until = f", for {format_hours(limit.hours * 3600)}" if limit else ""
        note(f"runner pid {os.getpid()} on campaign {campaign.name} ({len(campaign.runs)} runs{until})")
        run_dirs = {r.name: runs_dir / r.name for r in campaign.runs}
        with ResultsSync(run_dirs, results_dir, sync_every, on_problem=note) as sync:
            while not stop and not timed_out.is_set():
                states = campaign_states(campaign, runs_dir, results_dir)
                if _extend(states, runs_dir, total_steps, note, told):  # budgets the campaign file raised
                    states = campaign_states(campaign, runs_dir, results_dir)
                todo = [s for s in states if s.state in TODO and tried.get(s.spec.name, 0) < attempts]
                busy = [s.spec.name for s in states if s.state == RUNNING]
                threads: dict[str, int] = {}
                if todo:
                    for s in todo:
                        total_steps(s.spec)  # (composes and checks every run's config, once)
                if todo and limit is not None:
                    if limit.expired():
                        timed_out.set()
                        break
                    free = cores - len(busy)  # runs other processes hold take a core each
                    threads = (
                        plan_runs(estimates(states, {s.spec.name for s in todo}), free, limit)
                        if free > 0
                        else {}
                    )
                    if not threads and not busy:
                        note(
                            f"no run left can end in the {format_hours(limit.seconds_left())} left "
                            f"(by the speeds logged so far): {', '.join(s.spec.name for s in todo)} wait"
                        )
                        break
                    todo = [s for s in todo if s.spec.name in threads]
                if not todo:
                    if not busy:
                        break
                    say(f"waiting for {', '.join(busy)} (held by other processes)")
                    time.sleep(poll)
                    continue
                jobs = []
                for s in todo:
                    overrides, how = _job(s.spec, runs_dir / s.spec.name, note)
                    _record(s.spec, runs_dir / s.spec.name)
                    if limit is not None:
                        overrides = _with_threads(overrides, threads[s.spec.name])
                    jobs.append(overrides)
                    tried[s.spec.name] = tried.get(s.spec.name, 0) + 1
                    more = f" ({s.state})" if s.state in (LOST, FAILED) else ""
                    if limit is not None:
                        more += f" (torch_threads={threads[s.spec.name]})"
                    note(f"{how} {s.spec.name}{more}")
                launched[:] = [runs_dir / s.spec.name for s in todo]
                terminate.new_launch()
                launch_overrides = list(launcher)
                if limit is not None:  # (joblib runs one job in its own process only from two workers up)
                    launch_overrides.append(f"hydra.launcher.n_jobs={max(cores, 2)}")
                launching.set()
                if limit is not None:
                    batch = {s.spec.name: threads[s.spec.name] for s in todo}
                    threading.Thread(target=watch, args=(batch, time.time()), daemon=True).start()
                try:
                    returns = _launch(jobs, launch_overrides, runs_dir)
                except Exception as err:  # e.g. joblib's TerminatedWorkerError: a job was killed
                    note(f"launch ended early ({type(err).__name__}: {str(err).splitlines()[0][:200]})")
                    continue
                finally:
                    launching.clear()
                    sync.sync()
                for s, ret in zip(todo, returns, strict=True):
                    code = getattr(ret, "return_value", None)
                    name = s.spec.name
                    if isinstance(code, int) and code >= 128 and (name in yielded or timed_out.is_set()):
                        if name in yielded:
                            tried[name] -= 1  # checkpointed by the runner to plan again: not an attempt
                        continue
                    if isinstance(code, int) and code >= 128:
                        note(f"{name} stopped by signal {code - 128}")
                        stop.append(code - 128)
                    elif isinstance(code, BaseException) or code not in (0, None):
                        why = getattr(code, "message", "") or f"{code!r}"
                        note(f"{name} failed: {why}")
                        tried[name] = attempts  # a refused or diverged run is not retried here
                yielded.clear()
        states = campaign_states(campaign, runs_dir, results_dir)
        failed = any(s.state == FAILED for s in states) if limit else any(s.state in TODO for s in states)
        if sync.problem:  # the copies of some runs could not be written: runs and results disagree
            note(
                f"results not all copied: {sync.problem}: free some space or make it writable, then run "
                f"python -m torchrl_mega.campaign {campaign.name} again (it copies what is missing)"
            )
            failed = True
        note(_summary(states, before, timed_out.is_set() and limit, total_steps, stop[0] if stop else None))
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if lock is not None:
            os.close(lock)
    if stop:
        return 128 + stop[0]
    return 1 if failed else 0


def _record(spec: RunSpec, run_dir: Path) -> None:
    """Writes the campaign's overrides of this launch into the run directory (``RUN_FILE``), so that a
    campaign file edited later can be told apart."""
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / RUN_FILE).write_text(json.dumps({"overrides": list(spec.overrides)}) + "\n")


def _extend(
    states: list[RunState],
    runs_dir: Path,
    total_steps: Callable[[RunSpec], int],
    note: Callable[[str], None],
    told: set[str],
) -> bool:
    """Finished runs whose campaign file now asks for more env steps (and nothing else) go on: their
    summary is set aside, so that they resume to the new budget (``train.total_steps`` may change on
    resume). Any other change is reported once: the run is kept as it is. Returns whether one goes on."""
    extended = False
    for s in states:
        run_dir = runs_dir / s.spec.name
        if not s.done or not run_dir.is_dir() or not (changes := spec_changes(s.spec, run_dir)):
            continue
        done, total = int(s.summary.get("env_steps") or 0), total_steps(s.spec)
        if set(changes) == {"train.total_steps"} and s.state == FINISHED and total > done:
            os.replace(run_dir / SUMMARY_FILE, run_dir / f"summary.{done}.json")
            note(
                f"extend {s.spec.name} from {done:,} to {total:,} env steps "
                "(the campaign file raised train.total_steps)"
            )
            extended = True
        elif s.spec.name not in told:
            told.add(s.spec.name)
            why = (
                "it ended by the success rule"
                if s.state == SOLVED
                else "only a raised train.total_steps extends a run"
            )
            note(
                f"{s.spec.name} ended with other settings than the campaign file now gives "
                f"({format_changes(changes)}); kept ({why}): to run it anew, move {run_dir} and its "
                "results copy away"
            )
    return extended


def _summary(
    states: list[RunState],
    before: set[str],
    limit: TimeLimit | None,
    total_steps: Callable,
    signum: int | None = None,
) -> str:
    """The runner's last line: how many runs are done, which ended now, where the others stand."""
    done = [s.spec.name for s in states if s.done]
    why = f" at its time limit ({format_hours(limit.hours * 3600)})" if limit else ""
    if signum:
        why = f", stopped by {signal.Signals(signum).name}{why}"
    parts = [f"runner pid {os.getpid()} ends{why}: {len(done)} of {len(states)} runs done"]
    if now := [n for n in done if n not in before]:
        parts.append(f"ended now: {', '.join(now)}")
    stopped = [s for s in states if s.state in (RESUMABLE, RUNNING)]
    if stopped:
        parts.append(
            "stopped with a checkpoint: "
            + ", ".join(
                f"{s.spec.name} at env step {s.env_steps or 0:,} of {total_steps(s.spec):,}" for s in stopped
            )
        )
    for state, what in ((FAILED, "failed"), (QUEUED, "not started"), (LOST, "lost")):
        if names := [s.spec.name for s in states if s.state == state]:
            parts.append(f"{what}: {', '.join(names)}")
    return "; ".join(parts)
