"""One campaign job, as a Hydra launcher runs it: ``train.py``'s own ``main`` on the job's config.

The job's output goes to ``<run>/job.log`` (the launcher's workers share the runner's terminal), and its
exit status is returned instead of raised, so that one failing run does not end the launch of the others;
a failure is recorded in the run directory for ``status``. Under submitit a preempted job's requeue still
happens inside ``main`` (``RunStopped.hand_over``), before this returns.
"""

from __future__ import annotations

import contextlib
import importlib.util
import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from types import ModuleType

from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from torchrl_mega.campaign.state import FAILURE_FILE
from torchrl_mega.training.progress import SUMMARY_FILE
from torchrl_mega.training.setup import CONF_DIR

__all__ = ["JOB_LOG", "STOP_FILE", "run_train", "stop_requested"]

JOB_LOG = "job.log"
STOP_FILE = "runner.stop"  # in the runs directory: the runner was stopped by this signal; queued jobs skip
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


def run_train(cfg: DictConfig) -> int:
    """Runs ``train.py``'s ``main`` on ``cfg`` in the job's output directory; returns its exit status
    (0: finished or already finished, 2: refused or a bad setting, 3: diverged, 128 + n: stopped by
    signal n after a checkpoint)."""
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    failure = run_dir / FAILURE_FILE
    failure.unlink(missing_ok=True)
    log = run_dir / JOB_LOG
    if signum := stop_requested(run_dir.parent):  # a launcher still handing out queued jobs: none starts
        with open(log, "a") as fh:
            fh.write(
                f"not started: the campaign runner was stopped (signal {signum}); run it again to go on\n"
            )
        return 128 + signum
    code: int | str | None = 0
    message = ""
    with _output_to(log):
        try:
            _train_script().main(cfg)
        except SystemExit as exit_:
            if isinstance(exit_.code, int) and exit_.code < 0:  # submitit's exit after requeuing the job
                raise
            code = exit_.code
        except Exception as err:  # a traceback: kept in job.log, reported in one line
            import traceback

            traceback.print_exc()
            code, message = 1, f"{type(err).__name__}: {err}"
    code = code if isinstance(code, int) else (0 if code is None else 1)
    if code == 0 and not (run_dir / SUMMARY_FILE).is_file():
        _summary_from_checkpoint(run_dir)  # resume= of a run killed between its last checkpoint and summary
    if code != 0 and code < 128:  # (128 + n: a clean stop by signal n, resumable)
        message = message or _last_line(log)
        failure.write_text(json.dumps({"exit": code, "message": f"exit {code}: {message}"}) + "\n")
    return code
