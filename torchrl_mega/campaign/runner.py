"""The campaign runner: every unfinished run of a campaign, through a Hydra launcher, until none is left.

Each pass reads every run's state from its directory (:mod:`.state`), then hands the runs still to do, in
priority order, to the configured Hydra launcher as one batch of jobs (``launch(job_overrides,
initial_job_idx)``, what ``train.py -m`` does after its sweeper has expanded the overrides): joblib's
``n_jobs`` at once here, a SLURM job array under ``hydra/launcher=slurm``. A job is ``train.py``'s ``main``
(:func:`.job.run_train`) in ``<runs dir>/<run>``: ``resume=<run dir>`` where the directory holds an intact
checkpoint, else a fresh start there. What the runner adds to Hydra is only that choice, a lock that refuses
a second runner on the same campaign (each run directory has its own, ``RunGuard``'s), the results copy
(:mod:`.results`) and another pass after the launch: runs whose jobs were killed are launched again (at most
``attempts`` times per runner), runs another process still holds are waited for.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable, Sequence
from datetime import datetime
from pathlib import Path

from hydra import initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.hydra_config import HydraConfig
from hydra.core.plugins import Plugins
from hydra.types import HydraContext, RunMode

from torchrl_mega.campaign.job import STOP_FILE, run_train
from torchrl_mega.campaign.results import ResultsSync
from torchrl_mega.campaign.spec import Campaign, CampaignError, RunSpec
from torchrl_mega.campaign.state import (
    FAILED,
    LOST,
    QUEUED,
    RESUMABLE,
    RUNNING,
    campaign_states,
    has_checkpoint,
)
from torchrl_mega.training import ConfigError, compose_config, validate_config
from torchrl_mega.training.checkpoint import DamagedCheckpointError, MissingCheckpointError, find_checkpoint
from torchrl_mega.training.guard import acquire_lock, lock_holder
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
    except ConfigError:
        pid = lock_holder(runs_dir)
        raise CampaignError(
            f"campaign {campaign.name} is already being run (runner pid {pid or '?'}, runs in {runs_dir}): "
            f"one runner per campaign; see python -m torchrl_mega.campaign {campaign.name} status"
        ) from None


def _check(spec: RunSpec) -> None:
    try:
        validate_config(compose_config(*spec.overrides))
    except ConfigError as err:
        raise CampaignError(f"run {spec.name}: {err}") from None
    except Exception as err:  # Hydra's composition errors: a bad override or group option
        raise CampaignError(f"run {spec.name}: {str(err).splitlines()[0]}") from None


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


def run_campaign(
    campaign: Campaign,
    runs_dir: str | Path,
    results_dir: str | Path,
    *,
    launcher: Sequence[str] = ("hydra/launcher=joblib",),
    sync_every: float = 60.0,
    poll: float = 30.0,
    attempts: int = 3,
    say: Callable[[str], None] = print,
) -> int:
    """Runs every unfinished run of ``campaign`` until each is finished, solved or has failed; returns 0
    when all are done, 1 when some failed (their state and last line: ``status``), 130 / 143 when stopped
    by SIGINT / SIGTERM (the jobs checkpoint first).

    Args:
        campaign: from :func:`~torchrl_mega.campaign.load_campaign`.
        runs_dir: where the run directories go (checkpoints: outside the repository).
        results_dir: where each run's small artefacts are copied (``results/<campaign>`` in the repository).
        launcher: Hydra overrides choosing the launcher (:func:`launcher_overrides`).
        sync_every: seconds between results copies while jobs run.
        poll: seconds between looks at runs another process holds.
        attempts: launches per run per runner (a job killed with SIGKILL is launched again).
        say: where progress lines go.

    Raises:
        CampaignError: another runner holds the campaign, or a run's overrides are bad (nothing launched).
    """
    runs_dir, results_dir = Path(runs_dir).expanduser().resolve(), Path(results_dir).expanduser().resolve()
    runs_dir.mkdir(parents=True, exist_ok=True)
    lock = _lock(campaign, runs_dir)
    log_path = runs_dir / CAMPAIGN_LOG

    def note(line: str) -> None:
        say(line)
        with open(log_path, "a") as fh:
            fh.write(f"{datetime.now().isoformat(timespec='seconds')} {line}\n")

    stop: list[int] = []
    launched: list[Path] = []
    signalled: set[int] = set()
    launching = threading.Event()
    (runs_dir / STOP_FILE).unlink(missing_ok=True)  # (under the campaign's lock: an earlier runner's stop)

    def terminate_jobs() -> None:  # each running job checkpoints and exits
        for run_dir in launched:
            if (pid := lock_holder(run_dir)) and pid != os.getpid() and pid not in signalled:
                signalled.add(pid)
                os.kill(pid, signal.SIGTERM)

    def keep_terminating() -> None:  # a job that took its run's lock after the signal is stopped too
        while launching.is_set():
            terminate_jobs()
            time.sleep(0.5)

    def on_signal(signum: int, frame: object) -> None:
        first = not stop
        stop.append(signum)
        (runs_dir / STOP_FILE).write_text(f"{signum}\n")  # jobs the launcher has not started yet skip
        terminate_jobs()
        if first:
            threading.Thread(target=keep_terminating, daemon=True).start()

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    tried: dict[str, int] = {}
    failed = False
    try:
        note(f"runner pid {os.getpid()} on campaign {campaign.name} ({len(campaign.runs)} runs)")
        with ResultsSync({r.name: runs_dir / r.name for r in campaign.runs}, results_dir, sync_every) as sync:
            while not stop:
                states = campaign_states(campaign, runs_dir, results_dir)
                todo = [s for s in states if s.state in TODO and tried.get(s.spec.name, 0) < attempts]
                if not todo:
                    busy = [s.spec.name for s in states if s.state == RUNNING]
                    if not busy:
                        break
                    say(f"waiting for {', '.join(busy)} (held by other processes)")
                    time.sleep(poll)
                    continue
                for s in todo:
                    _check(s.spec)
                jobs = []
                for s in todo:
                    overrides, how = _job(s.spec, runs_dir / s.spec.name, note)
                    jobs.append(overrides)
                    tried[s.spec.name] = tried.get(s.spec.name, 0) + 1
                    note(f"{how} {s.spec.name}" + (f" ({s.state})" if s.state in (LOST, FAILED) else ""))
                launched[:] = [runs_dir / s.spec.name for s in todo]
                launching.set()
                try:
                    returns = _launch(jobs, list(launcher), runs_dir)
                except Exception as err:  # e.g. joblib's TerminatedWorkerError: a job was killed
                    note(f"launch ended early ({type(err).__name__}: {str(err).splitlines()[0][:200]})")
                    continue
                finally:
                    launching.clear()
                    sync.sync()
                for s, ret in zip(todo, returns, strict=True):
                    code = getattr(ret, "return_value", None)
                    if isinstance(code, BaseException) or code not in (0, None):
                        note(f"{s.spec.name} ended with {code!r}")
                        if isinstance(code, int) and code >= 128:
                            stop.append(code - 128)
                        else:
                            tried[s.spec.name] = attempts  # a refused or diverged run is not retried here
        states = campaign_states(campaign, runs_dir, results_dir)
        failed = any(s.state in TODO for s in states)
        done = sum(s.done for s in states)
        note(f"runner pid {os.getpid()} ends: {done} of {len(states)} runs done")
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        if lock is not None:
            os.close(lock)
    if stop:
        return 128 + stop[0]
    return 1 if failed else 0
