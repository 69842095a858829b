"""Checkpoints that survive a kill at any moment: write aside, then swap in."""

from __future__ import annotations

import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torchrl.data import TensorDictReplayBuffer

CHECKPOINT_DIR = "checkpoint"


class MissingCheckpointError(FileNotFoundError):
    """Raised with a one-line message when ``resume=`` points at nothing resumable."""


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


def save_checkpoint(
    run_dir: str | Path, state: dict[str, Any], replay: TensorDictReplayBuffer | None = None
) -> Path:
    """Writes ``state`` (``torch.save``-able) and the replay buffer under ``run_dir/checkpoint``.

    Everything goes to ``checkpoint.tmp`` first and replaces the previous checkpoint only once complete, so
    a run killed while saving keeps its last good checkpoint.
    """
    run_dir = Path(run_dir)
    final, tmp, old = (
        run_dir / CHECKPOINT_DIR,
        run_dir / f"{CHECKPOINT_DIR}.tmp",
        run_dir / f"{CHECKPOINT_DIR}.old",
    )
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    torch.save({**state, "rng": rng_state()}, tmp / "state.pt")
    if replay is not None:
        replay.dumps(tmp / "replay")
    (tmp / "COMPLETE").touch()
    shutil.rmtree(old, ignore_errors=True)
    if final.exists():
        final.rename(old)
    tmp.rename(final)
    shutil.rmtree(old, ignore_errors=True)
    return final


def training_state(config: dict, **stateful: Any) -> dict[str, Any]:
    """The checkpoint payload: the config plus ``name -> obj.state_dict()`` for each stateful piece."""
    return {"config": config, **{name: obj.state_dict() for name, obj in stateful.items()}}


def restore_training_state(state: dict[str, Any], **stateful: Any) -> None:
    """Loads each ``name`` of a :func:`training_state` payload into the object passed under that name."""
    for name, obj in stateful.items():
        obj.load_state_dict(state[name])


def find_checkpoint(run_dir: str | Path) -> Path:
    """The complete checkpoint of a run directory (falls back to the previous one if a swap was cut short)."""
    run_dir = Path(run_dir).expanduser()
    if not run_dir.is_dir():
        raise MissingCheckpointError(
            f"resume={run_dir}: no such run directory (pass the run's output directory)"
        )
    for name in (CHECKPOINT_DIR, f"{CHECKPOINT_DIR}.old"):
        if (run_dir / name / "COMPLETE").exists():
            return run_dir / name
    raise MissingCheckpointError(
        f"resume={run_dir}: no complete checkpoint in it "
        "(checkpoints are written every train.checkpoint_every steps and at the end)"
    )


def load_checkpoint(path: str | Path, replay: TensorDictReplayBuffer | None = None) -> dict[str, Any]:
    """Loads a :func:`save_checkpoint` checkpoint; restores the replay buffer in place and the RNGs."""
    path = Path(path)
    state = torch.load(path / "state.pt", weights_only=False, map_location="cpu")
    if replay is not None and (path / "replay").exists():
        replay.loads(path / "replay")
    set_rng_state(state.pop("rng"))
    return state
