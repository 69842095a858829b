"""Checkpoints that no kill can lose and no damage can slip through.

A run directory holds numbered checkpoints and a pointer to the newest::

    checkpoints/000007/          complete: state.pt, replay/, MANIFEST.json (size and CRC-32 of every file)
    checkpoints/000008.partial/  being written (garbage if the run was killed)
    checkpoint -> checkpoints/000007   symlink, swapped atomically, for readers of the old layout's path

A save writes ``N.partial``, syncs it, writes its manifest last and renames it to ``N``: that rename is the
commit, so at every instruction the newest committed directory is complete. Older checkpoints are only
removed after the commit (renamed to ``*.trash`` first, so a half-deleted one is never mistaken for a
checkpoint); the previous one is kept as a fallback for damage found later. :func:`find_checkpoint` takes the
newest directory whose files match its manifest, falling back to older ones. Run directories of the old
layout (``checkpoint/``, ``checkpoint.old/``, ``checkpoint.tmp/`` with a ``COMPLETE`` marker) are read as
well, and moved into ``checkpoints/`` by the first save.
"""

from __future__ import annotations

import faulthandler
import io
import json
import logging
import os
import pickle
import random
import re
import shutil
import zipfile
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tensordict import TensorDict, is_tensor_collection
from torchrl.data import TensorDictReplayBuffer, TensorStorage

CHECKPOINT_DIR = "checkpoint"  # the pointer (a symlink; a directory in the old layout)
CHECKPOINTS_DIR = "checkpoints"
MANIFEST = "MANIFEST.json"
KEEP = 2  # complete checkpoints kept after a save: the newest and one fallback
PARTIAL, TRASH = ".partial", ".trash"
# the old layout, oldest first, each with the number it gets when a save moves it into checkpoints/
LEGACY = ((f"{CHECKPOINT_DIR}.old", 0), (CHECKPOINT_DIR, 1), (f"{CHECKPOINT_DIR}.tmp", 2))
LEGACY_MARKER = "COMPLETE"
# free space asked for beyond the checkpoint's own size: file-system blocks, metadata, the small files (at
# most SPACE_SLACK; for a small checkpoint, 1 MiB and half its size)
SPACE_MARGIN, SPACE_SLACK = 0.05, 16 * 2**20
_CHUNK = 1 << 20
_NUMBERED = re.compile(r"^(\d+)(\..*)?$")
# what torch.load and the replay's loads raise on a damaged file
_READ_ERRORS = (OSError, RuntimeError, EOFError, ValueError, pickle.UnpicklingError)

log = logging.getLogger(__name__)


class MissingCheckpointError(FileNotFoundError):
    """Raised with a one-line message when ``resume=`` points at nothing resumable."""


class DamagedCheckpointError(MissingCheckpointError):
    """A checkpoint whose files do not match its manifest (or cannot be read), and no older one to use."""


class CheckpointWriteError(MissingCheckpointError):
    """A checkpoint that could not be written (e.g. a full disk); the previous checkpoint is kept.

    A :class:`MissingCheckpointError` so that ``train.py`` prints its one-line message and stops.
    """


def rng_state() -> dict[str, Any]:
    state = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(), "python": random.getstate()}
    if torch.cuda.is_available():
        state["cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    if "cuda" in state and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(state["cuda"])


# -- the file-system steps of a save: one helper each, so that tests can kill a save at any of them ---------
def _mkdir(path: Path) -> None:
    path.mkdir(parents=True, exist_ok=True)


def _write_file(path: Path, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def _dump_replay(replay: TensorDictReplayBuffer, path: Path) -> None:
    if len(replay) == 0:  # (an empty storage cannot be dumped) its writer may hold unfinished episodes
        replay.writer.dumps(path / "writer")
        return
    # the replay storage is written through memory maps: a write the disk cannot hold is a SIGBUS, which
    # faulthandler at least names (the free-space check before the save is what prevents it)
    with _faulthandler():
        replay.dumps(path)


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _rename(src: Path, dst: Path) -> None:
    os.rename(src, dst)


def _write_pointer(run_dir: Path, target: Path) -> None:
    """Points ``run_dir/checkpoint`` at ``target`` by renaming a new symlink over it (atomic)."""
    link, tmp = run_dir / CHECKPOINT_DIR, run_dir / f"{CHECKPOINT_DIR}.link{PARTIAL}"
    tmp.unlink(missing_ok=True)
    os.symlink(target.relative_to(run_dir), tmp)
    os.replace(tmp, link)


def _remove_tree(path: Path) -> None:
    shutil.rmtree(path, ignore_errors=True)


# -- saving ------------------------------------------------------------------------------------------------
def save_checkpoint(
    run_dir: str | Path, state: dict[str, Any], replay: TensorDictReplayBuffer | None = None
) -> Path:
    """Writes ``state`` (``torch.save``-able, plus the RNG states) and the replay buffer as a new numbered
    checkpoint of ``run_dir`` and returns its directory. An empty replay buffer saves its writer alone:
    the episodes it holds until they end.

    The previous checkpoint stays complete until the new one is: a kill at any moment leaves the newest
    committed checkpoint loadable. A checkpoint the disk cannot hold is not started, and a failed write is
    cleaned up; both raise :class:`CheckpointWriteError` and keep the previous checkpoint.
    """
    run_dir = Path(run_dir)
    root = run_dir / CHECKPOINTS_DIR
    buffer = io.BytesIO()
    torch.save({**state, "rng": rng_state()}, buffer)
    payload = buffer.getvalue()
    try:
        _mkdir(root)
        _adopt_legacy(run_dir)
        for path in _garbage(root):
            _remove_tree(path)
    except OSError as err:
        raise _write_error(root, root, err, _free(run_dir)) from err
    _ensure_space(run_dir, len(payload) + _replay_nbytes(replay))

    number = _next_number(root)
    partial, final = root / f"{number:06d}{PARTIAL}", root / f"{number:06d}"
    try:
        _mkdir(partial)
        _write_file(partial / "state.pt", payload)
        if replay is not None:
            _dump_replay(replay, partial / "replay")
        manifest = _manifest(_file_records(partial))
        for path in sorted(partial.rglob("*"), reverse=True):  # the files first, then their directories
            _fsync(path)
        _write_file(partial / MANIFEST, manifest)
        _fsync(partial)
        _rename(partial, final)  # the commit
        _fsync(root)
    except (OSError, RuntimeError) as err:  # torch reports failed writes as RuntimeError
        free = _free(run_dir)  # (before the partial files are removed)
        _remove_tree(partial)
        raise _write_error(root, final, err, free) from err
    try:
        _write_pointer(run_dir, final)
        _fsync(run_dir)
    except OSError as err:  # the checkpoint is committed; only the convenience link is stale
        log.warning("%s not pointed at %s (%s)", run_dir / CHECKPOINT_DIR, final, _one_line(err))
    _prune(root, keep=KEEP)
    return final


def _write_error(root: Path, path: Path, err: BaseException, free: int | None = None) -> CheckpointWriteError:
    reason = _one_line(err)
    if not (isinstance(err, OSError) and err.strerror) and free is not None and free < SPACE_SLACK:
        reason = f"no space left on device: {_mib(free)} free"  # torch's writers say "iostream error"
    return CheckpointWriteError(f"checkpoint {path} could not be written ({reason}); " + _kept(root))


def _free(path: Path) -> int | None:
    try:
        return shutil.disk_usage(path).free
    except OSError:
        return None


def _replay_nbytes(replay: TensorDictReplayBuffer | None) -> int:
    """What the replay dump writes, less its small files (the storage is written at its full capacity)."""
    if replay is None:
        return 0
    data = getattr(getattr(replay, "_storage", None), "_storage", None)
    if is_tensor_collection(data):
        return int(data.bytes())
    if isinstance(data, torch.Tensor):
        return data.nbytes
    return 0


def _ensure_space(run_dir: Path, nbytes: int) -> None:
    """Raises :class:`CheckpointWriteError` unless ``nbytes`` fit on the disk, deleting fallback checkpoints
    (oldest first) only when that makes them fit: the newest checkpoint is never touched.

    A memory-mapped write past a full disk ends the process with SIGBUS, so the check comes before writing.
    """
    need = int(nbytes * (1 + SPACE_MARGIN)) + min(SPACE_SLACK, 2**20 + nbytes // 2)
    free = shutil.disk_usage(run_dir).free
    if free >= need:
        return
    root = run_dir / CHECKPOINTS_DIR
    fallbacks = list(reversed(_committed(root)[1:]))  # oldest first
    sizes = [_disk_size(path) for path in fallbacks]
    if free + sum(sizes) < need:  # deleting them all would not make room: keep them
        raise CheckpointWriteError(
            f"checkpoint needs {_mib(need)} but {run_dir} has {_mib(free)} free (no space left on device); "
            + _kept(root)
        )
    for path, size in zip(fallbacks, sizes, strict=True):
        log.warning("%s: removing the older checkpoint %s to make room for the new one", run_dir, path.name)
        _remove(path, root)
        free += size
        if free >= need:
            return


def _disk_size(path: Path) -> int:
    """The bytes a directory's files take on the disk (their blocks)."""
    return sum(p.lstat().st_blocks * 512 for p in path.rglob("*") if p.is_file() and not p.is_symlink())


def _kept(root: Path) -> str:
    """What is left and how to go on, after a save that could not be written."""
    kept, run_dir = _newest_committed(root), root.parent
    if kept is None:
        return "there is no earlier checkpoint: free some space and start the run again"
    return (
        f"the last good checkpoint {kept} is kept: free some space, then continue with: "
        f"python train.py resume={run_dir}"
    )


def _adopt_legacy(run_dir: Path) -> None:
    """Moves old-layout checkpoints into ``checkpoints/`` (newest first, so that an interrupted move never
    leaves an old-layout directory newer than a numbered one) and removes the incomplete ones."""
    root = run_dir / CHECKPOINTS_DIR
    for name, number in reversed(LEGACY):
        path = run_dir / name
        if path.is_symlink() or not path.is_dir():
            continue
        target = root / f"{number:06d}"
        if (path / LEGACY_MARKER).is_file() and not os.path.lexists(target):
            _rename(path, target)
            if name == CHECKPOINT_DIR:  # the pointer's name is free now
                _write_pointer(run_dir, _newest_committed(root) or target)
        else:
            _remove(path, root)


def _remove(path: Path, root: Path) -> None:
    """Deletes a directory so that no half-deleted copy ever carries a checkpoint's name: renamed into the
    garbage of ``root`` first (which the next save clears if this one is cut short)."""
    trash = root / f"{path.name}{TRASH}"
    _remove_tree(trash)
    _rename(path, trash)
    _remove_tree(trash)


def _prune(root: Path, keep: int) -> None:
    """Keeps the new checkpoint and the newest ``keep - 1`` older ones that verify (a damaged one is no
    fallback), and removes the rest."""
    committed = _committed(root)
    kept = committed[:1]  # the checkpoint just written
    for path in committed[1:]:
        if len(kept) < keep and _verify(path) is None:
            kept.append(path)
        else:
            _remove(path, root)
    for path in _garbage(root):
        _remove_tree(path)


def _file_records(directory: Path) -> dict[str, list[int]]:
    """``relative path -> [size, CRC-32]`` of every file under ``directory`` (about 3 GB/s)."""
    records = {}
    for path in sorted(directory.rglob("*")):
        if path.is_file():
            records[path.relative_to(directory).as_posix()] = [path.stat().st_size, _crc32(path)]
    return records


def _manifest(records: dict[str, list[int]]) -> bytes:
    """JSON, one file a line: ``{"version": 1, "files": {"state.pt": [size, crc32], ...}}``."""
    lines = ",\n".join(f"  {json.dumps(name)}: {json.dumps(record)}" for name, record in records.items())
    return ('{"version": 1, "files": {\n' + lines + "\n}}\n").encode()


def _crc32(path: Path) -> int:
    crc = 0
    with open(path, "rb") as f:
        while chunk := f.read(_CHUNK):
            crc = zlib.crc32(chunk, crc)
    return crc


# -- finding and loading -----------------------------------------------------------------------------------
def find_checkpoint(run_dir: str | Path) -> Path:
    """The newest intact checkpoint of a run directory.

    A damaged newest checkpoint (a file of the wrong size or checksum, a missing file) is reported in one
    logged line and the previous one is used; with none left this raises :class:`DamagedCheckpointError`.
    """
    run_dir = Path(run_dir).expanduser()
    if not run_dir.is_dir():
        raise MissingCheckpointError(
            f"resume={run_dir}: no such run directory (pass the run's output directory)"
        )
    problems = []
    for path in _candidates(run_dir):
        problem = _verify(path)
        if problem is None:
            if problems:
                log.warning("%s; using the older checkpoint %s", problems[0], path)
            return path
        problems.append(problem)
    if problems:
        raise DamagedCheckpointError(
            f"resume={run_dir}: {problems[0]}, and no older intact checkpoint to fall back on "
            "(restore the file from a backup or start a new run)"
        )
    raise MissingCheckpointError(
        f"resume={run_dir}: no complete checkpoint in it "
        "(checkpoints are written every train.checkpoint_every steps and at the end)"
    )


def load_checkpoint(path: str | Path, replay: TensorDictReplayBuffer | None = None) -> dict[str, Any]:
    """Loads a :func:`save_checkpoint` checkpoint; restores the replay buffer in place and the RNGs.

    Its files are checked against its manifest first: a damaged checkpoint raises
    :class:`DamagedCheckpointError` instead of loading (e.g. zeros where a truncated file ended).
    """
    path = Path(path)
    problem = _verify(path)
    if problem is not None:
        raise DamagedCheckpointError(f"{problem} (resume=<run dir> falls back on an older checkpoint)")
    try:
        state = torch.load(path / "state.pt", weights_only=False, map_location="cpu")
        if replay is not None and (path / "replay").exists():
            _load_replay(replay, path / "replay")
    except _READ_ERRORS as err:  # an old-layout checkpoint, which has no manifest to check
        raise DamagedCheckpointError(f"checkpoint {path} cannot be read: {_one_line(err)}") from err
    set_rng_state(state.pop("rng"))
    return state


def _load_replay(replay: TensorDictReplayBuffer, path: Path) -> None:
    """``replay.loads(path)`` into a storage at least as large as the one saved: a larger one (a run extended
    to more env steps) holds the saved transitions in its first slots and has the rest free. An empty
    buffer's dump is its writer's alone."""
    if not (path / "storage").exists():
        replay.writer.loads(path / "writer")
        return
    storage = replay._storage
    saved, capacity = _saved_capacity(path / "storage"), getattr(storage, "max_size", None)
    if saved is None or capacity is None or saved == capacity or not isinstance(storage, TensorStorage):
        replay.loads(path)
        return
    if saved > capacity:  # loading would drop transitions
        raise DamagedCheckpointError(
            f"checkpoint {path.parent} holds a replay of {saved} transitions, more than this run's buffer of "
            f"{capacity}: resume with train.buffer_size={saved} or more"
        )
    storage.max_size = saved  # TorchRL loads into a storage of the saved size ...
    try:
        replay.loads(path)
    finally:
        grow_storage(storage, capacity)  # ... which then grows


def grow_storage(storage: TensorStorage, capacity: int) -> None:
    """Grows a tensor storage to ``capacity`` slots in place, keeping what it holds (new slots are zeros)."""
    if storage.initialized:
        data = storage._storage
        extra = capacity - data.shape[0]
        if extra < 0:
            raise ValueError(f"cannot shrink a storage of {data.shape[0]} slots to {capacity}")

        def grow(t: torch.Tensor) -> torch.Tensor:
            return torch.cat([t, t.new_zeros((extra, *t.shape[1:]))])

        storage._storage = (
            grow(data) if isinstance(data, torch.Tensor) else data.apply(grow, batch_size=[capacity])
        )
    storage.max_size = int(capacity)


def _saved_capacity(path: Path) -> int | None:
    """The number of slots of a dumped tensor storage (memory-mapped, so nothing is read), or ``None``."""
    try:
        return int(TensorDict.load_memmap(path).batch_size[0])
    except (OSError, RuntimeError, ValueError, KeyError, IndexError, TypeError):
        return None


def _candidates(run_dir: Path) -> list[Path]:
    """Checkpoint directories, newest first: the committed numbered ones, then the old layout's."""
    legacy = [run_dir / name for name, _ in reversed(LEGACY)]
    legacy = [p for p in legacy if not p.is_symlink() and (p / LEGACY_MARKER).is_file()]
    return _committed(run_dir / CHECKPOINTS_DIR) + legacy


def _committed(root: Path) -> list[Path]:
    """The committed (numbered, no suffix) checkpoint directories under ``root``, newest first."""
    if not root.is_dir():
        return []
    numbered = [p for p in root.iterdir() if p.name.isdigit() and p.is_dir()]
    return sorted(numbered, key=lambda p: int(p.name), reverse=True)


def _newest_committed(root: Path) -> Path | None:
    committed = _committed(root)
    return committed[0] if committed else None


def _garbage(root: Path) -> list[Path]:
    return [p for p in root.iterdir() if p.name.endswith((PARTIAL, TRASH))] if root.is_dir() else []


def _next_number(root: Path) -> int:
    numbers = [int(m.group(1)) for p in root.iterdir() if (m := _NUMBERED.match(p.name))]
    return max(numbers, default=max(n for _, n in LEGACY)) + 1


def _verify(path: Path) -> str | None:
    """``None`` if the checkpoint at ``path`` is intact, else a one-line description of what is wrong."""
    manifest_path = path / MANIFEST
    if not manifest_path.is_file():
        if (path / LEGACY_MARKER).is_file():
            return _verify_legacy(path)
        return f"checkpoint {path} is incomplete (no {MANIFEST})"
    try:
        files = json.loads(manifest_path.read_text())["files"]
    except (OSError, ValueError, KeyError, TypeError):
        return f"checkpoint {path} is damaged: unreadable {MANIFEST}"
    for name, (size, _) in files.items():  # sizes first: cheap, and what a truncation or full disk leaves
        try:
            actual = (path / name).stat().st_size
        except OSError:
            return f"checkpoint {path} is damaged: {name} is missing"
        if actual != size:
            return f"checkpoint {path} is damaged: {name} has {actual} bytes instead of {size}"
    for name, (_, crc) in files.items():
        try:
            if _crc32(path / name) != crc:
                return f"checkpoint {path} is damaged: {name} does not match its checksum"
        except OSError as err:
            return f"checkpoint {path} is damaged: {name} cannot be read ({_one_line(err)})"
    return None


def _verify_legacy(path: Path) -> str | None:
    """An old-layout checkpoint has no manifest: only ``state.pt`` can be checked (its zip records CRCs)."""
    state = path / "state.pt"
    if not state.is_file():
        return f"checkpoint {path} is damaged: state.pt is missing"
    try:
        with zipfile.ZipFile(state) as archive:
            bad = archive.testzip()
    except (OSError, zipfile.BadZipFile, EOFError) as err:
        return f"checkpoint {path} is damaged: state.pt cannot be read ({_one_line(err)})"
    return None if bad is None else f"checkpoint {path} is damaged: state.pt's {bad} fails its CRC"


# -- small things ------------------------------------------------------------------------------------------
@contextmanager
def _faulthandler() -> Iterator[None]:
    was_enabled = faulthandler.is_enabled()
    try:
        faulthandler.enable()
    except (AttributeError, ValueError, io.UnsupportedOperation):  # a stderr without a file descriptor
        pass
    try:
        yield
    finally:
        if not was_enabled:
            faulthandler.disable()


def _one_line(err: BaseException) -> str:
    if isinstance(err, OSError) and err.strerror:
        return err.strerror + (f": {err.filename}" if err.filename else "")
    text = str(err).strip().splitlines()
    return text[0] if text else type(err).__name__


def _mib(nbytes: int) -> str:
    return f"{nbytes / 2**20:.0f} MiB"


def training_state(config: dict, **stateful: Any) -> dict[str, Any]:
    """The checkpoint payload: the config plus ``name -> obj.state_dict()`` for each stateful piece."""
    return {"config": config, **{name: obj.state_dict() for name, obj in stateful.items()}}


# pieces checkpoints hold since a later version: an older checkpoint restores without them (they start empty)
ADDED_LATER = ("episodes", "losses")


def restore_training_state(state: dict[str, Any], **stateful: Any) -> None:
    """Loads each ``name`` of a :func:`training_state` payload into the object passed under that name."""
    for name, obj in stateful.items():
        if name in ADDED_LATER and name not in state:
            continue
        obj.load_state_dict(state[name])
