"""Run set-up: seeding, threads, and what ``resume=`` means."""

from __future__ import annotations

import random
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, OmegaConf

from torchrl_mega.training.checkpoint import find_checkpoint
from torchrl_mega.training.factories import ConfigError, replay_capacity

# what train.py can return to a sweeper (its run summary's keys)
OBJECTIVES = ("test_success", "best_test_success", "mean_test_success")


def setup_run(
    cfg: DictConfig, output_dir: Path, overrides: list[str] | None = None
) -> tuple[DictConfig, Path, Path | None]:
    """Returns ``(config, run directory, checkpoint to resume or None)`` and seeds everything.

    With ``resume=<run dir>`` the run continues in its own directory with the configuration it was started
    with (stored in its checkpoint); other overrides of the resuming command are ignored,
    except an explicit ``train.total_steps=...`` (e.g. to train longer).
    """
    resume_from = None
    run_dir = Path(output_dir)
    if cfg.get("resume"):
        run_dir = Path(str(cfg.resume)).expanduser().resolve()
        resume_from = find_checkpoint(run_dir)
        total = cfg.train.total_steps
        # the checkpoint holds the resolved configuration the run was built with (buffer size included)
        cfg = OmegaConf.create(torch.load(resume_from / "state.pt", weights_only=False)["config"])
        if any(o.startswith("train.total_steps=") for o in overrides or []):
            cfg.train.total_steps = total
        cfg.resume = str(run_dir)
    else:  # fix the capacity in the config the checkpoints store, so a resume with more steps keeps it
        cfg.train.buffer_size = replay_capacity(cfg)
    objective = cfg.train.get("objective", "test_success")
    if objective not in OBJECTIVES:
        raise ConfigError(f"train.objective={objective!r}: choose one of {', '.join(OBJECTIVES)}")
    if cfg.get("torch_threads"):
        torch.set_num_threads(int(cfg.torch_threads))
    random.seed(cfg.seed)
    np.random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)
    if str(cfg.device).startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"device={cfg.device} but no CUDA device is visible: use device=cpu")
    return cfg, run_dir, resume_from
