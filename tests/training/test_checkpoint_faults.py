"""A save killed at any file-system step, twice in a row, or failing to write never costs the last good
checkpoint (issue 13.1 and 13.8). ``benchmarks/fault_injection.py`` does the same with real SIGKILLs."""

from __future__ import annotations

import os
import resource
import shutil
import signal
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from itertools import count
from pathlib import Path

import pytest
import torch

from torchrl_mega.training import MissingCheckpointError, save_checkpoint
from torchrl_mega.training import checkpoint as ckpt

from .test_checkpoint import contents, loaded, replay_at, save_step

STEPS = {step: replay_at(step) for step in range(1, 5)}
EXPECTED = {step: contents(replay) for step, replay in STEPS.items()}


class Killed(BaseException):
    """A SIGKILL: no ``except`` clause sees it and no clean-up runs after it."""


def _cut_write(real: Callable, path: Path, data: bytes) -> None:
    real(path, data[: len(data) // 2])


def _cut_dump(real: Callable, replay, path: Path) -> None:
    real(replay, path)
    biggest = max((p for p in path.rglob("*") if p.is_file()), key=lambda p: p.stat().st_size)
    os.truncate(biggest, biggest.stat().st_size // 2)


def _cut_removal(real: Callable, path: Path) -> None:
    files = [p for p in path.rglob("*") if p.is_file()] if path.is_dir() else []
    if files:
        files[0].unlink()


def _cut_pointer(real: Callable, run_dir: Path, target: Path) -> None:
    os.symlink(target, run_dir / "checkpoint.link.partial")


# each file-system step of a save, with what it leaves when the kill comes half-way through it
HELPERS = {
    "_mkdir": None,
    "_write_file": _cut_write,
    "_dump_replay": _cut_dump,
    "_rename": None,
    "_write_pointer": _cut_pointer,
    "_remove_tree": _cut_removal,
}
# the same steps as the operating system sees them (what the layout before issue 13 used as well)
SYSCALLS = [(os, "rename"), (os, "replace"), (os, "symlink"), (shutil, "rmtree")]
LEFTOVERS = (".partial", ".trash", ".tmp", ".old")  # of this layout and the one before


@contextmanager
def kill_at(monkeypatch: pytest.MonkeyPatch, step: int, where: str) -> Iterator[list[str]]:
    """Kills the process (raises :class:`Killed`) at file-system step ``step``, counted from 0; yields the
    steps done. ``where="helpers"`` cuts the step half-way, ``"syscalls"`` comes before it."""
    done: list[str] = []

    def wrap(real: Callable, name: str, cut: Callable | None) -> Callable:
        def step_(*args, **kwargs):
            if len(done) == step:
                if cut is not None:
                    cut(real, *args, **kwargs)
                raise Killed
            done.append(name)
            return real(*args, **kwargs)

        return step_

    with monkeypatch.context() as patch:
        patch.setattr(os, "fsync", lambda fd: None)  # a kill, unlike a power cut, loses no written data
        if where == "helpers":
            for name, cut in HELPERS.items():
                patch.setattr(ckpt, name, wrap(getattr(ckpt, name), name, cut))
        else:
            for module, name in SYSCALLS:
                patch.setattr(module, name, wrap(getattr(module, name), name, None))
        yield done


def killed_save(run_dir: Path, step: int, kill: int, where: str, monkeypatch: pytest.MonkeyPatch) -> bool:
    """Saves checkpoint ``step``, killed at file-system step ``kill``: whether it came before the end."""
    with kill_at(monkeypatch, kill, where):
        try:
            save_checkpoint(run_dir, {"step": step, "weights": _weights(step)}, STEPS[step])
        except Killed:
            return True
    return False


def _weights(step: int) -> torch.Tensor:
    return torch.full((3,), float(step))


def resumed_step(run_dir: Path) -> int:
    """The step of the checkpoint a resume loads; its replay must be that step's."""
    try:
        step, replay = loaded(run_dir)
    except MissingCheckpointError as err:
        pytest.fail(f"no checkpoint to resume: {err}")
    assert replay == EXPECTED[step]
    return step


@pytest.mark.parametrize("where", ["helpers", "syscalls"])
def test_two_kills_in_a_row_at_every_pair_of_steps_keep_a_complete_checkpoint(tmp_path, monkeypatch, where):
    # issue 13.1: two badly timed kills of the old swap left "no complete checkpoint"
    template = tmp_path / "template"
    for step in (1, 2):
        save_step(template, step)
    pairs = 0
    for first in count():
        once = tmp_path / f"{first}"
        shutil.copytree(template, once, symlinks=True)
        first_killed = killed_save(once, 3, first, where, monkeypatch)
        after_first = resumed_step(once)
        # a kill never goes back past the newest complete save, and a finished save is what resumes
        assert after_first == 3 if not first_killed else after_first in (2, 3), (first, after_first)
        for second in count():
            twice = tmp_path / f"{first}-{second}"
            shutil.copytree(once, twice, symlinks=True)
            second_killed = killed_save(twice, 4, second, where, monkeypatch)
            after_second = resumed_step(twice)
            if second_killed:
                assert after_second in (after_first, 4), (first, second, after_second)
            else:
                assert after_second == 4, (first, second)
            # and the next save after the kills cleans up: no leftovers, at most the newest two checkpoints
            save_step(twice, 4)
            left = [p.name for p in twice.rglob("*") if p.name.endswith(LEFTOVERS)]
            assert not left and len(list(twice.glob("checkpoints/*"))) <= 2, (first, second, left)
            assert resumed_step(twice) == 4
            shutil.rmtree(twice)
            pairs += 1
            if not second_killed:
                break
        shutil.rmtree(once)
        if not first_killed:
            break
    print(f"{where}: {first + 1} kill points in the first save, {pairs} pairs")


def test_kill_at_every_step_of_the_first_save_of_an_old_layout_run(tmp_path, monkeypatch):
    from .test_checkpoint import legacy_save

    template = tmp_path / "template"
    legacy_save(template, "checkpoint.old", 1)
    legacy_save(template, "checkpoint", 2)
    for kill in count():
        run_dir = tmp_path / f"{kill}"
        shutil.copytree(template, run_dir, symlinks=True)
        killed = killed_save(run_dir, 3, kill, "helpers", monkeypatch)
        assert resumed_step(run_dir) == 3 if not killed else resumed_step(run_dir) in (2, 3), kill
        if not killed:
            break


def test_a_write_that_fails_is_a_one_line_error_that_keeps_the_previous_checkpoint(tmp_path):
    # issue 13.8: a failed write left a partial checkpoint behind a traceback. A file-size limit makes the
    # replay dump's files fail to grow, as a full disk does.
    save_step(tmp_path, 1)
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    handler = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (20_000, hard))
    try:
        with pytest.raises(MissingCheckpointError) as err:
            save_checkpoint(tmp_path, {"step": 2, "weights": _weights(2)}, replay_at(2, capacity=4000))
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        signal.signal(signal.SIGXFSZ, handler)
    message = str(err.value)
    assert "\n" not in message and "could not be written" in message and "000003 is kept" in message
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == ["000003"]
    assert resumed_step(tmp_path) == 1
    save_step(tmp_path, 2)
    assert resumed_step(tmp_path) == 2
