"""Extending a finished run (``resume=RUN train.total_steps=<more>``) keeps every transition it stored."""

import importlib.util
import json
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict import TensorDict

from tests.training.conftest import CONF
from tests.training.test_logs import TINY
from torchrl_mega.training import RunProgress, find_checkpoint, save_checkpoint, setup_run

ROOT = Path(__file__).resolve().parents[2]
# test_logs' tiny PointMaze run, with the replay in its checkpoint and one checkpoint, at the end
RUN = [
    *TINY,
    *"train.checkpoint_replay=true train.eval_every=0 train.log_every=0 train.checkpoint_every=0".split(),
]


def _train_module():
    spec = importlib.util.spec_from_file_location("train_script", ROOT / "train.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _setup(overrides, output_dir):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return setup_run(compose("config", overrides=overrides), output_dir, overrides)


def _stored(run_dir: Path) -> tuple[int, torch.Tensor, int]:
    """``(stored transitions, their episode ids, slots)`` of a run's newest checkpoint."""
    storage = find_checkpoint(run_dir) / "replay" / "storage"
    length = json.loads((storage / "storage_metadata.json").read_text())["len"]
    data = TensorDict.load_memmap(storage)
    return length, data["episode"][:length].flatten(), data.batch_size[0]


def test_an_extended_run_keeps_every_transition(tmp_path):
    train = _train_module()
    cfg, run_dir, _ = _setup(RUN, tmp_path / "run")
    train.train(cfg, run_dir)
    first_len, first_episodes, first_slots = _stored(run_dir)
    assert first_len == 400 and first_slots == 400 + 4 * 50  # the whole run (and its last episodes) fits

    extend = [f"resume={run_dir}", "train.total_steps=1000"]
    cfg, run_dir, checkpoint = _setup(extend, tmp_path / "hydra")
    assert cfg.train.buffer_size == 1000 + 4 * 50  # grown with the budget
    train.train(cfg, run_dir, checkpoint)
    length, episodes, slots = _stored(run_dir)
    # nothing overwritten: all 1000 env steps are stored, the first run's episodes among them
    assert (length, slots) == (1000, 1200)
    assert torch.equal(episodes[:first_len], first_episodes) and episodes.unique().numel() == 1000 // 50


def test_a_bounded_buffer_stays_bounded_when_extended(tmp_path):
    # train.buffer_size set by the user: a ring of that size, before and after the extension
    cfg, run_dir, _ = _setup([*RUN, "train.buffer_size=500"], tmp_path / "run")
    progress = RunProgress.every(0, 0, 0)
    progress.env_steps = 400
    save_checkpoint(run_dir, {"config": OmegaConf.to_container(cfg), "progress": progress.state_dict()})
    cfg, _, _ = _setup([f"resume={run_dir}", "train.total_steps=1000"], tmp_path / "hydra")
    assert cfg.train.buffer_size == 500
