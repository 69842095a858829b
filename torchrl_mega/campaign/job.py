"""One campaign job, as a Hydra launcher runs it: ``train.py``'s own ``main`` on the job's config.

The job's output goes to ``<run>/job.log`` (the launcher's workers share the runner's terminal), and its
exit status is returned instead of raised, so that one failing run does not end the launch of the others;
a failure is recorded in the run directory for ``status``. Under submitit a preempted job's requeue still
happens inside ``main`` (``RunStopped.hand_over``), before this returns.
"""

from __future__ import annotations

import contextlib
import gc
import importlib.util
import json
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from torchrl_mega.campaign.state import FAILURE_FILE
from torchrl_mega.training.progress import SUMMARY_FILE
from torchrl_mega.training.setup import CONF_DIR

__all__ = ["JOB_LOG", "RUNNER_ENV", "STOP_FILE", "JobExit", "run_train", "stop_requested"]

JOB_LOG = "job.log"
STOP_FILE = "runner.stop"  # in the runs directory: the runner was stopped by this signal; queued jobs skip
RUNNER_ENV = "TORCHRL_MEGA_CAMPAIGN_RUNNER"  # the runner's pid, for its launcher's worker processes
TRAIN_SCRIPT = CONF_DIR.parent / "train.py"
_MODULE = "_torchrl_mega_train_script"


def _train_script() -> ModuleType:
    """``train.py`` of this repository, imported once per process."""
    if _MODULE not in sys.modules:
        spec = importlib.util.spec_from_file_location(_MODULE, TRAIN_SCRIPT)
        module = importlib.util.module_from_spec(spec)
        sys.modules[_MODULE] = module
        spec.loader.exec_module(module)
    return sys.modules[_MODULE]


@contextlib.contextmanager
def _output_to(path: Path) -> Iterator[None]:
    """Sends this process's stdout and stderr (file descriptors 1 and 2 too) to ``path``, appending."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = os.dup(1), os.dup(2)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    try:
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        yield
    finally:
        sys.stdout.flush()
        sys.stderr.flush()
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for f in (fd, *saved):
            os.close(f)


def _last_line(path: Path) -> str:
    try:
        lines = [line for line in path.read_text(errors="replace").splitlines() if line.strip()]
    except OSError:
        return ""
    errors = [line for line in lines if line.startswith("error:")]
    return (errors or lines or [""])[-1][:300]


def _summary_from_checkpoint(run_dir: Path) -> None:
    import torch

    from torchrl_mega.training import find_checkpoint
    from torchrl_mega.training.progress import RunProgress, write_summary

    state = torch.load(find_checkpoint(run_dir) / "state.pt", weights_only=False, map_location="cpu")
    progress = RunProgress()
    progress.load_state_dict(state["progress"])
    total = int(state["config"]["train"]["total_steps"])
    write_summary(
        run_dir, progress.summary(), solved=progress.env_steps < total and progress.solved_at is not None
    )


def stop_requested(runs_dir: Path) -> int | None:
    """The signal that stopped the campaign's runner, if one did since it started (its ``STOP_FILE``)."""
    try:
        return int((runs_dir / STOP_FILE).read_text().strip() or 0) or None
    except (OSError, ValueError):
        return None


class JobExit(int):
    """A job's exit status (an ``int``) with its one-line ``message`` (empty when it succeeded)."""

    message: str

    def __new__(cls, code: int, message: str = "") -> JobExit:
        exit_ = super().__new__(cls, code)
        exit_.message = message
        return exit_

    def __reduce__(self) -> tuple:  # (joblib's workers send it back pickled)
        return JobExit, (int(self), self.message)


class _StoppedBeforeTraining(BaseException):
    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


def _stop_before_training(signum: int, frame: object) -> None:
    """SIGINT / SIGTERM before ``train.py``'s ``RunGuard`` takes them (building the run): the job ends at
    once; a resumed run's checkpoint is untouched, a new run starts again next time."""
    raise _StoppedBeforeTraining(signum)


_job_running = threading.Event()
_watchdog: list[threading.Thread] = []


def _watch_runner(parent: int) -> None:
    """Ends this worker process when its runner is gone (``kill -9``): a running job is stopped as by
    SIGTERM (it checkpoints) first; an idle worker exits at once."""
    while os.getppid() == parent:
        time.sleep(1.0)
    if _job_running.is_set():
        os.kill(os.getpid(), signal.SIGTERM)
        while _job_running.is_set():
            time.sleep(0.2)
    os._exit(128 + signal.SIGTERM)


def _start_watchdog() -> None:
    """In a launcher's worker process (not the runner itself, named by ``RUNNER_ENV``): watch the runner."""
    runner = os.environ.get(RUNNER_ENV)
    if _watchdog or not runner or str(os.getpid()) == runner or os.getppid() != int(runner):
        return
    _watchdog.append(threading.Thread(target=_watch_runner, args=(int(runner),), daemon=True))
    _watchdog[0].start()


def run_train(cfg: DictConfig) -> JobExit:
    """Runs ``train.py``'s ``main`` on ``cfg`` in the job's output directory; returns its exit status
    (0: finished or already finished, 1: an error, 2: refused or a bad setting, 3: diverged, 128 + n:
    stopped by signal n, after a checkpoint if training had begun) with the failure's one line.

    A job in a worker process of the runner ends with it: a runner killed with SIGKILL stops its jobs as
    SIGTERM would (they checkpoint), and its idle workers exit."""
    _start_watchdog()
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    log = run_dir / JOB_LOG
    failure = run_dir / FAILURE_FILE
    if signum := stop_requested(run_dir.parent):  # a launcher still handing out queued jobs: none starts
        with contextlib.suppress(OSError):
            with open(log, "a") as fh:
                fh.write(
                    f"not started: the campaign runner was stopped (signal {signum}); run it again to go on\n"
                )
        return JobExit(128 + signum)
    code: int | str | None = 0
    message = ""
    in_main = threading.current_thread() is threading.main_thread()
    previous = {}
    if in_main and os.environ.get(RUNNER_ENV) != str(os.getpid()):  # (the runner's own handlers stay)
        previous = {s: signal.signal(s, _stop_before_training) for s in (signal.SIGINT, signal.SIGTERM)}
    _job_running.set()
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        failure.unlink(missing_ok=True)
        with _output_to(log):
            try:
                _train_script().main(cfg)
            except SystemExit as exit_:
                if isinstance(exit_.code, int) and exit_.code < 0:  # submitit's exit after requeuing the job
                    raise
                code = exit_.code
            except _StoppedBeforeTraining as stopped:
                code = 128 + stopped.signum
                print(f"stopped by signal {stopped.signum} while not training: its checkpoints are unchanged")
            except Exception as err:  # a traceback: kept in job.log, reported in one line
                import traceback

                traceback.print_exc()
                code, message = 1, f"{type(err).__name__}: {err}"
            finally:
                gc.collect()  # the run's files closed here: what they fail to flush goes to job.log
        code = code if isinstance(code, int) else (0 if code is None else 1)
        if code == 0 and not (run_dir / SUMMARY_FILE).is_file():  # resume= of a run killed between its
            _summary_from_checkpoint(run_dir)  # last checkpoint and its summary
    except _StoppedBeforeTraining as stopped:
        code = 128 + stopped.signum
    except OSError as err:  # the run directory cannot be written (a full or read-only disk)
        code, message = 1, f"cannot write into {run_dir}: {err.strerror or err}"
    finally:
        _job_running.clear()
        for signum, handler in previous.items():
            signal.signal(signum, handler)
    if code != 0 and code < 128:  # (128 + n: a clean stop by signal n, resumable)
        message = f"exit {code}: {message or _last_line(log)}"
        with contextlib.suppress(OSError):  # (a full disk: the runner still reports the line)
            failure.write_text(json.dumps({"exit": code, "message": message}) + "\n")
    return JobExit(code, message)
