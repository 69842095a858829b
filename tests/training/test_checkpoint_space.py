"""The free space a checkpoint asks for is sized to it: a small checkpoint fits where a few MiB are free."""

import shutil
from collections import namedtuple

import pytest
import torch

from torchrl_mega.training import find_checkpoint, save_checkpoint
from torchrl_mega.training.checkpoint import CheckpointWriteError

Usage = namedtuple("Usage", "total used free")


def test_a_small_checkpoint_needs_little_more_than_its_size(tmp_path, monkeypatch):
    free = 3 * 2**20  # 3 MiB free; the checkpoint is 0.8 MB
    monkeypatch.setattr(shutil, "disk_usage", lambda path: Usage(10 * free, 9 * free, free))
    save_checkpoint(tmp_path, {"weights": torch.zeros(200_000)})
    assert find_checkpoint(tmp_path).name == "000003"
    with pytest.raises(CheckpointWriteError, match=r"checkpoint needs \d+ MiB but .* has 3 MiB free"):
        save_checkpoint(tmp_path, {"weights": torch.zeros(1_000_000)})  # 4 MB: it does not fit
