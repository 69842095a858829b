"""A full or read-only disk stops a run with one line that keeps the newest checkpoint and says how to go on;
a save deletes a fallback checkpoint only when that makes it fit."""

from __future__ import annotations

import errno
import os
import shutil
import sys
from collections import namedtuple
from pathlib import Path

import pytest

from tests.training.test_shutdown import ARGS
from tests.training.test_train import ROOT, run
from torchrl_mega.training import MissingCheckpointError, save_checkpoint
from torchrl_mega.training import checkpoint as ckpt

from .test_checkpoint import replay_at, save_step

Usage = namedtuple("Usage", "total used free")
MiB = 2**20


def _fake_disk(monkeypatch, run_dir: Path, free: int) -> None:
    """``shutil.disk_usage`` of a disk with ``free`` bytes left now, which deleting files under ``run_dir``
    gives back."""
    start = ckpt._disk_size(run_dir)
    monkeypatch.setattr(
        shutil, "disk_usage", lambda path: Usage(10**12, 0, free + start - ckpt._disk_size(run_dir))
    )


def _committed(run_dir: Path) -> list[str]:
    return sorted(p.name for p in (run_dir / "checkpoints").iterdir())


def test_a_save_that_cannot_fit_keeps_the_fallback(tmp_path, monkeypatch):
    save_step(tmp_path, 1)
    save_step(tmp_path, 2)
    before = _committed(tmp_path)
    _fake_disk(monkeypatch, tmp_path, free=MiB // 2)  # a checkpoint asks for 1 MiB or more beyond it
    with pytest.raises(MissingCheckpointError) as err:
        save_checkpoint(tmp_path, {"step": 3}, replay_at(3))
    message = str(err.value)
    assert _committed(tmp_path) == before == ["000003", "000004"]  # nothing deleted for nothing
    assert "\n" not in message and "no space left on device" in message
    assert message.endswith(
        f"the last good checkpoint {tmp_path}/checkpoints/000004 is kept: free some space, then continue "
        f"with: python train.py resume={tmp_path}"
    )


def test_a_fallback_is_deleted_only_when_that_makes_the_save_fit(tmp_path, monkeypatch):
    save_step(tmp_path, 1)
    save_step(tmp_path, 2)
    fallback = ckpt._disk_size(tmp_path / "checkpoints" / "000003")
    monkeypatch.setattr(ckpt, "SPACE_SLACK", 0)
    monkeypatch.setattr(ckpt, "SPACE_MARGIN", 0.0)
    _fake_disk(monkeypatch, tmp_path, free=1000)
    with pytest.raises(MissingCheckpointError, match="no space left on device"):
        ckpt._ensure_space(tmp_path, 1000 + fallback + 1)  # one byte more than deleting it would give
    assert _committed(tmp_path) == ["000003", "000004"]
    ckpt._ensure_space(tmp_path, 1000 + fallback)  # exactly what it gives: deleted, and the save fits
    assert _committed(tmp_path) == ["000004"]


def test_a_torch_write_failing_on_a_full_disk_says_the_disk_is_full(tmp_path, monkeypatch):
    # torch's C++ writers report ENOSPC as "basic_ios::clear: iostream error"
    save_step(tmp_path, 1)
    frees = iter([64 * MiB])  # room at the check before the save, then the disk fills

    def dump(replay, path):
        path.mkdir()
        raise RuntimeError("basic_ios::clear: iostream error")

    monkeypatch.setattr(shutil, "disk_usage", lambda path: Usage(10**12, 0, next(frees, MiB // 2)))
    monkeypatch.setattr(ckpt, "_dump_replay", dump)
    with pytest.raises(MissingCheckpointError) as err:
        save_checkpoint(tmp_path, {"step": 2}, replay_at(2))
    assert str(err.value).startswith(
        f"checkpoint {tmp_path}/checkpoints/000004 could not be written (no space left on device: 0 MiB "
        f"free); the last good checkpoint {tmp_path}/checkpoints/000003 is kept: free some space"
    )
    assert _committed(tmp_path) == ["000003"]


# -- train.py on a full or read-only disk --------------------------------------------------------------------
@pytest.fixture(scope="module")
def finished(tmp_path_factory) -> Path:
    """A run of 200 env steps that finished with its checkpoint."""
    tmp = tmp_path_factory.mktemp("finished")
    run([*ARGS, "train.total_steps=200", f"hydra.run.dir={tmp}/run"], tmp)
    return tmp / "run"


def _extend(run_dir: Path, tmp: Path, driver: list[str] | None = None, hydra_dir: Path | None = None):
    """``train.py resume=<run_dir>`` to 400 env steps, evaluated every 100 (optionally under ``driver``)."""
    hydra_dir = hydra_dir or tmp / "hydra"
    args = [
        f"resume={run_dir}",
        "train.total_steps=400",
        "train.eval_every=100",
        f"hydra.run.dir={hydra_dir}",
    ]
    if driver is None:
        return run(args, tmp, check=False)
    import subprocess

    env = {**os.environ, "PYTHONWARNINGS": "ignore", "HYDRA_FULL_ERROR": "0"}
    return subprocess.run(
        [sys.executable, "-c", READ_ONLY, *driver, str(ROOT / "train.py"), *args],
        cwd=tmp,
        capture_output=True,
        text=True,
        timeout=240,
        env=env,
    )


def _newest(run_dir: Path) -> Path:
    return max((p for p in (run_dir / "checkpoints").iterdir() if p.name.isdigit()), key=lambda p: p.name)


def _only_error_line(stderr: str) -> str:
    assert "Traceback" not in stderr and "Logging error" not in stderr and "Exception ignored" not in stderr
    errors = [line for line in stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1, stderr
    return errors[0]


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full (a disk that is always full)")
def test_disk_full_between_checkpoints_is_one_line(finished, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(finished, run_dir, symlinks=True)
    newest = _newest(run_dir)
    scalars = run_dir / "logs" / "scalars"
    with open(scalars / "buffer_size.csv", "a") as f:  # a row past the checkpoint: a logged warning drops it
        f.write("250,1.0\n")
    (scalars / "test_success.csv").unlink()
    (scalars / "test_success.csv").symlink_to("/dev/full")  # the next evaluation's row: ENOSPC
    hydra_dir = tmp_path / "hydra"
    hydra_dir.mkdir()
    (hydra_dir / "train.log").symlink_to("/dev/full")  # Hydra's own log on the full disk
    proc = _extend(run_dir, tmp_path, hydra_dir=hydra_dir)
    assert proc.returncode == 1, proc.stderr[-3000:]
    assert _only_error_line(proc.stderr) == (
        f"error: cannot write into {run_dir}: No space left on device; the last good checkpoint {newest} "
        f"(env step 200) is kept: free some space, then continue with: python train.py resume={run_dir}"
    )
    assert _newest(run_dir) == newest and "dropped 1 log rows" in proc.stdout  # (the console has it)


# train.py with every open for writing under a directory refused as a read-only file system does
READ_ONLY = """
import errno, os, runpy, sys
target = sys.argv[1]
def hook(event, args):
    if event == "open" and isinstance(args[0], (str, os.PathLike)):
        path, mode, flags = os.fspath(args[0]), args[1] or "", args[2] if isinstance(args[2], int) else 0
        writes = any(c in mode for c in "wax+") or flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT)
        if writes and path.startswith(target):
            raise OSError(errno.EROFS, os.strerror(errno.EROFS), path)
sys.addaudithook(hook)
sys.argv = sys.argv[2:]
runpy.run_path(sys.argv[0], run_name="__main__")
"""


def test_run_directory_turned_read_only_is_one_line(finished, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(finished, run_dir, symlinks=True)
    newest = _newest(run_dir)
    proc = _extend(run_dir, tmp_path, driver=[f"{run_dir}/logs"])
    assert proc.returncode == 1, proc.stderr[-3000:]
    line = _only_error_line(proc.stderr)
    assert line.startswith(f"error: cannot write {run_dir}/logs/scalars/") and line.endswith(
        f".csv: Read-only file system; the last good checkpoint {newest} (env step 200) is kept: make it "
        f"writable again, then continue with: python train.py resume={run_dir}"
    )
    assert errno.EROFS == 30
