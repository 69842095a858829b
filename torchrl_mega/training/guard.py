"""What keeps a run's directory consistent: one process at a time, a clean stop on SIGINT / SIGTERM, and no
diverged weights acted on or saved."""

from __future__ import annotations

import errno
import logging
import os
import signal
import sys
import threading
from collections.abc import Callable
from itertools import chain
from pathlib import Path
from types import FrameType
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase, TensorDictSequential
from torch import nn

from torchrl_mega.training.checkpoint import (
    DamagedCheckpointError,
    MissingCheckpointError,
    find_checkpoint,
)
from torchrl_mega.training.factories import ConfigError

try:
    import fcntl
except ImportError:  # Windows: no advisory locks; runs are not guarded against a second process
    fcntl = None  # type: ignore[assignment]

LOCK_FILE = ".lock"
# SLURM counts the restarts of a requeued job (preemption, submitit's requeue on timeout): such a job runs
# the same command again, so its directory holds its own checkpoint, to continue
REQUEUE_COUNT = "SLURM_RESTART_COUNT"
Handler = Callable[[int, FrameType | None], Any]


class NonFiniteError(RuntimeError):
    """The weights, or the actor's actions, are NaN or infinite: training diverged."""


class RunStopped(Exception):
    """SIGINT / SIGTERM stopped the run after a whole step and a checkpoint."""

    def __init__(self, signum: int, step: int, run_dir: Path, previous: Handler | None = None) -> None:
        self.signum, self.step, self.run_dir, self.previous = signum, step, run_dir, previous
        self.exit_code = 128 + signum  # what a shell reports for a process the signal ended
        super().__init__(
            f"{signal.Signals(signum).name} at env step {step}, checkpoint saved; "
            f"continue with: python train.py resume={run_dir}"
        )

    def hand_over(self) -> None:
        """Calls the handler that was installed before ours (submitit's, which requeues the job and exits)."""
        if callable(self.previous) and self.previous is not signal.default_int_handler:
            self.previous(self.signum, None)


class RunGuard:
    """Holds a run directory's lock and turns SIGINT / SIGTERM into a request to stop after the current step.

    Used as a context manager around training. A second process on the same directory gets a one-line
    :class:`ConfigError`; the lock is the operating system's, so a killed run never leaves it stale. A second
    signal ends the process at once (the last complete checkpoint stays). SIGUSR2, which submitit uses for
    preemption and time-outs, is taken over only where a handler is installed: it is called after the
    checkpoint (:meth:`RunStopped.hand_over`). Not entered (e.g. ``train()`` called from a test), it does
    nothing and never asks to stop.
    """

    def __init__(self, run_dir: str | Path) -> None:
        self.run_dir = Path(run_dir)
        self.signum: int | None = None
        self._previous: dict[int, Handler | int | None] = {}
        self._lock: int | None = None

    @property
    def stop_requested(self) -> bool:
        return self.signum is not None

    def stopped(self, step: int) -> RunStopped:
        """The exception that ends a run stopped at ``step`` (after its checkpoint)."""
        assert self.signum is not None
        previous = self._previous.get(self.signum)
        return RunStopped(self.signum, step, self.run_dir, previous if callable(previous) else None)

    def __enter__(self) -> RunGuard:
        self._lock = acquire_lock(self.run_dir)
        if threading.current_thread() is threading.main_thread():  # (only there can handlers be installed)
            signals = [signal.SIGINT, signal.SIGTERM]
            if hasattr(signal, "SIGUSR2") and callable(signal.getsignal(signal.SIGUSR2)):
                signals.append(signal.SIGUSR2)
            for signum in signals:
                self._previous[signum] = signal.signal(signum, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for signum, previous in self._previous.items():
            signal.signal(signum, previous if previous is not None else signal.SIG_DFL)
        self._previous.clear()
        if self._lock is not None:
            os.close(self._lock)  # releases the lock
            self._lock = None

    def _handle(self, signum: int, frame: FrameType | None) -> None:
        name = signal.Signals(signum).name
        # os.write, not print: the signal may have interrupted a print to the same stream
        if self.signum is not None:
            os.write(
                2, f"error: second {name}: stopped at once; the last complete checkpoint is kept\n".encode()
            )
            os._exit(128 + signum)
        self.signum = signum
        os.write(
            2, f"{name}: stopping after this step to save a checkpoint ({name} again: at once)\n".encode()
        )


def acquire_lock(run_dir: Path) -> int | None:
    """Locks ``run_dir`` for this process (creating it) and returns the lock's file descriptor."""
    if fcntl is None:
        return None
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        fd = os.open(run_dir / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as err:
        raise ConfigError(f"cannot write to the run directory {run_dir}: {err.strerror or err}") from None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise ConfigError(_in_use(run_dir, _lock_pid(run_dir))) from None
    os.ftruncate(fd, 0)
    os.write(fd, f"{os.getpid()}\n".encode())
    return fd


def lock_holder(run_dir: Path) -> int | None:
    """The pid written by the live process that holds ``run_dir``'s lock (0 if unreadable), or ``None``."""
    path = run_dir / LOCK_FILE
    if fcntl is None or not path.is_file():
        return None
    try:
        fd = os.open(path, os.O_RDWR)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return _lock_pid(run_dir)
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return None
    finally:
        os.close(fd)


def _lock_pid(run_dir: Path) -> int:
    try:
        return int((run_dir / LOCK_FILE).read_text().strip() or 0)
    except (OSError, ValueError):
        return 0


def _in_use(run_dir: Path, pid: int) -> str:
    by = f" (pid {pid})" if pid else ""
    return f"{run_dir} is in use by another run{by}: wait for it to end, or choose another directory"


def requeued() -> bool:
    """Whether this process is a requeued SLURM job (which runs its original command again)."""
    try:
        return int(os.environ.get(REQUEUE_COUNT) or 0) > 0
    except ValueError:
        return False


def holds_checkpoint(run_dir: Path) -> bool:
    try:
        find_checkpoint(run_dir)
    except DamagedCheckpointError:
        return True  # an earlier run's, even if unreadable
    except MissingCheckpointError:
        return False
    return True


def run_dir_problem(run_dir: Path, *, fresh: bool) -> str | None:
    """Why a run cannot use ``run_dir`` now (one line), or ``None``: another process holds it, or a fresh run
    would start over an earlier run's checkpoint (a requeued job continues it instead)."""
    pid = lock_holder(run_dir)
    if pid is not None:
        return _in_use(run_dir, pid)
    if fresh and not requeued() and holds_checkpoint(run_dir):
        return (
            f"{run_dir} holds the checkpoint of an earlier run: continue it with resume={run_dir}, "
            "or give a new run another hydra.run.dir"
        )
    return None


# -- the disk: full, read-only, failing ----------------------------------------------------------------------
# what a write into the run directory can fail with that no code change fixes, and what to do about it
DISK_ERRORS = {
    errno.ENOSPC: "free some space",
    errno.EDQUOT: "free some space",
    errno.EFBIG: "free some space",
    errno.EROFS: "make it writable again",
    errno.EACCES: "make it writable again",
    errno.EPERM: "make it writable again",
    errno.EIO: "check the disk",
}


def is_disk_error(err: BaseException) -> bool:
    """Whether ``err`` is a write the disk refused (full, read-only, failing), not a bug."""
    return isinstance(err, OSError) and err.errno in DISK_ERRORS


def disk_error_advice(run_dir: Path, err: OSError) -> str:
    """One line for a run a disk error stopped: what happened, the checkpoint that is kept, how to go on."""
    where = err.filename or f"into {run_dir}"  # (a failed flush names no file)
    what = f"cannot write {where}: {err.strerror or os.strerror(err.errno)}"
    fix = DISK_ERRORS.get(err.errno, "fix the disk")
    try:
        path = find_checkpoint(run_dir)
        step = torch.load(path / "state.pt", weights_only=False, map_location="cpu")["progress"]["env_steps"]
    except (MissingCheckpointError, OSError, RuntimeError, KeyError):
        return f"{what}; no checkpoint was written yet: {fix} and start the run again"
    return (
        f"{what}; the last good checkpoint {path} (env step {step}) is kept: {fix}, then continue with: "
        f"python train.py resume={run_dir}"
    )


def quiet_file_logging(logger: logging.Logger | None = None) -> None:
    """Makes the file handlers of ``logger`` (the root logger: Hydra's ``train.log``) drop a record the disk
    refuses instead of printing a traceback for it (the console handlers still show it)."""
    for handler in (logger or logging.getLogger()).handlers:
        if isinstance(handler, logging.FileHandler):
            handler.handleError = _drop_on_disk_error.__get__(handler)  # type: ignore[method-assign]


def _drop_on_disk_error(handler: logging.Handler, record: logging.LogRecord) -> None:
    if not is_disk_error(sys.exc_info()[1]):
        logging.Handler.handleError(handler, record)


# -- divergence ----------------------------------------------------------------------------------------------
class FiniteActions(TensorDictModuleBase):
    """Raises :class:`NonFiniteError` if an action is NaN or infinite, before any env acts on it.

    Appended to the actor: one reduction and one host sync per env step, on ``[envs, action dim]`` values.
    """

    def __init__(self, key: str = "action") -> None:
        super().__init__()
        self.in_keys = [key]
        self.out_keys = [key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if not bool(torch.isfinite(tensordict.get(self.in_keys[0])).all()):
            raise NonFiniteError("the actor's actions are not finite (its weights diverged)")
        return tensordict


def finite_actions(policy: TensorDictModuleBase) -> TensorDictSequential:
    """``policy`` followed by a :class:`FiniteActions` check of its ``"action"``."""
    return TensorDictSequential(policy, FiniteActions())


def check_finite(agent: nn.Module, step: int, inputs: TensorDictBase | None = None) -> None:
    """Raises :class:`NonFiniteError` naming the first non-finite parameters or buffers of ``agent``, or if
    its actor's actions on ``inputs`` (e.g. the last batch) are not finite: finite weights can be large
    enough to overflow (a LayerNorm's variance), which only the actions show.

    One host sync for all tensors and one small forward: called where weights are logged or saved, not at
    every step.
    """
    tensors = [t for t in chain(agent.parameters(), agent.buffers()) if t.is_floating_point()]
    if tensors and not bool(torch.stack([torch.isfinite(t).all() for t in tensors]).all()):
        named = chain(agent.named_parameters(), agent.named_buffers())
        bad = [name for name, t in named if t.is_floating_point() and not bool(torch.isfinite(t).all())]
        shown = ", ".join(bad[:3]) + (f" and {len(bad) - 3} more" if len(bad) > 3 else "")
        raise NonFiniteError(f"non-finite weights at env step {step} ({shown})")
    actor = getattr(agent, "actor", None)
    if inputs is not None and actor is not None:
        device = next(actor.parameters()).device
        with torch.no_grad():
            out = actor(inputs.select(*actor.in_keys).to(device))
        if not all(bool(torch.isfinite(out.get(key)).all()) for key in actor.out_keys):
            raise NonFiniteError(
                f"the actor's actions are not finite at env step {step} (its weights diverged)"
            )


def divergence_advice(run_dir: Path, lr: float) -> str:
    """What is left of a diverged run and the command that continues it with a smaller learning rate
    (``agent.lr`` may change on resume)."""
    try:
        state = torch.load(find_checkpoint(run_dir) / "state.pt", weights_only=False, map_location="cpu")
        step = state["progress"]["env_steps"]
    except MissingCheckpointError:
        return f"no checkpoint was written yet: start again with an agent.lr below {lr:g}"
    return (
        f"the checkpoint of env step {step} is kept (checked before it was saved); continue it with a "
        f"smaller learning rate: python train.py resume={run_dir} agent.lr={lr / 10:g}"
    )
