"""Settings for the whole suite: the tests under tests/ and the docstring examples of torchrl_mega."""

import os
from pathlib import Path

import pytest
import torch

os.environ.setdefault("MUJOCO_GL", "egl")
# one thread per process: pytest-xdist runs one worker per core, and more threads would only contend
torch.set_num_threads(1)


def pytest_xdist_auto_num_workers(config: pytest.Config) -> int | None:
    """``-n auto`` (pyproject.toml) starts no worker for a single test file: a worker's start-up (importing
    torch) takes longer than most files. Otherwise pytest-xdist's own count (one per core)."""
    paths = [a.split("::")[0] for a in config.args]
    if len(paths) == 1 and Path(paths[0]).is_file():
        return 0
    return None


@pytest.fixture(autouse=True)
def _seed():
    torch.manual_seed(0)


def _write_run(run_dir, config: dict, scalars: dict) -> None:
    """A run directory as train.py leaves it: ``.hydra/config.yaml`` and ``logs/scalars/<metric>.csv``."""
    import yaml

    (run_dir / ".hydra").mkdir(parents=True)
    (run_dir / ".hydra" / "config.yaml").write_text(yaml.safe_dump(config))
    (run_dir / "logs" / "scalars").mkdir(parents=True)
    for metric, values in scalars.items():
        lines = "".join(f"{step},{value}\n" for step, value in values)
        (run_dir / "logs" / "scalars" / f"{metric}.csv").write_text(lines)


@pytest.fixture(scope="session")
def example_runs(tmp_path_factory) -> dict:
    """The run directories the examples of ``torchrl_mega.plotting`` read: ``sweep``, a multirun folder of
    2 selectors x 2 seeds (jobs 0-3), and ``run_dir``, its job 2 (MEGA, seed 0), whose checkpoint holds a
    replay buffer of 300 PointMaze transitions (6 random-action episodes) written as train.py writes them."""
    from torchrl.data import LazyMemmapStorage, TensorDictReplayBuffer

    from torchrl_mega.envs import make_torchrl_goal_env
    from torchrl_mega.replay import RFAABWriter
    from torchrl_mega.training.checkpoint import save_checkpoint

    sweep = tmp_path_factory.mktemp("example") / "sweep"
    for job, (selector, seed) in enumerate([("env", 0), ("env", 1), ("mega", 0), ("mega", 1)]):
        config = {"env": {"name": "pointmaze"}, "selector": {"name": selector}, "seed": seed}
        success = [(5000, 0.1 * (job + 1)), (10000, 0.2 * (job + 1))]
        _write_run(sweep / str(job), config, {"test_success": success, "ag_entropy": [(5000, 1.0 + seed)]})
    run_dir = sweep / "2"
    env = make_torchrl_goal_env("torchrl_mega/PointMaze-v0", num_envs=2, max_episode_steps=50)
    env.set_seed(0)
    torch.manual_seed(0)  # the random actions: the same buffer whichever test builds it first
    replay = TensorDictReplayBuffer(storage=LazyMemmapStorage(1000), writer=RFAABWriter())
    replay.extend(env.rollout(150, break_when_any_done=False))
    save_checkpoint(run_dir, {"env_steps": 300}, replay)
    return {"sweep": sweep, "run_dir": run_dir}


@pytest.fixture(autouse=True)
def _example_runs_for_plotting_doctests(request) -> None:
    # only the plotting examples need run directories: the rest of the suite does not build them
    if type(request.node).__name__ == "DoctestItem" and request.node.name.startswith("torchrl_mega.plotting"):
        request.getfixturevalue("doctest_namespace").update(request.getfixturevalue("example_runs"))
