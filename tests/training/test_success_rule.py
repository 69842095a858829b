"""The success rule (train.stop_at_success), the run summary, PointMaze's cells_reached scalar and the
logged speed of a resumed run."""

import json
import time

import numpy as np
import pytest
import scipy.stats
import torch
from tensordict import TensorDict

from tests.training.test_train import SHORT_EPISODES, run
from torchrl_mega.envs.pointmaze import cell_of
from torchrl_mega.plotting.coverage import achieved_goals, cells_reached_by_step
from torchrl_mega.plotting.runs import read_scalars
from torchrl_mega.training import EpisodeStats, RunProgress, compose_config
from torchrl_mega.training.factories import ConfigError, validate_config

# every evaluation meets a threshold of 0: the rule completes at the third one (env step 600)
POINTMAZE = ["env=pointmaze", "selector=mega", *SHORT_EPISODES, "env.max_episode_steps=50"]
POINTMAZE += ["train.eval_every=200", "train.log_every=200", "train.total_steps=1200"]
POINTMAZE += ["train.success_threshold=0.0"]


def test_success_rule_books_the_first_of_consecutive_successes():
    progress = RunProgress()
    for step, success in [(1, 0.9), (2, 0.95), (3, 0.2), (4, 0.9), (5, 1.0), (6, 0.91), (7, 0.0)]:
        progress.env_steps = step
        progress.record_test(success, threshold=0.9, evals=3)
    assert progress.solved_at == 6 and progress.success_streak == 0
    assert progress.summary()["solved_at"] == 6
    restored = RunProgress()
    restored.load_state_dict(progress.state_dict())  # a checkpoint keeps it
    assert restored.solved_at == 6


@pytest.mark.parametrize("key, value", [("train.success_evals", 0), ("train.success_threshold", 1.5)])
def test_bad_success_rule_is_one_line(key, value):
    cfg = compose_config("env=pointmaze", f"{key}={value}")
    with pytest.raises(ConfigError, match=f"{key}={value}: must be"):
        validate_config(cfg)


def test_stop_at_success_ends_the_run_there_and_says_so(tmp_path):
    run([*POINTMAZE, "train.stop_at_success=true", f"hydra.run.dir={tmp_path}/run"], tmp_path)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert (summary["end"], summary["solved_at"], summary["env_steps"]) == ("solved", 600, 600)
    scalars = tmp_path / "run" / "logs" / "scalars"
    assert read_scalars(scalars / "test_success.csv").steps.tolist() == [200, 400, 600]  # no extra one
    assert (scalars / "test_success.csv").read_text().count("\n") == 3
    # cells_reached, logged incrementally, is the count over every stored achieved goal of the run
    cells = read_scalars(scalars / "cells_reached.csv")
    assert cells.steps.tolist() == [200, 400, 600]
    goals = achieved_goals(tmp_path / "run")
    assert len(goals) == 600 and cells.values[-1] == cells_reached_by_step(goals, [600])[0] >= 1
    assert (cells.values[1:] >= cells.values[:-1]).all()
    # cell_entropy: the entropy of every stored achieved goal's cell histogram (scipy on the saved goals)
    entropy = read_scalars(scalars / "cell_entropy.csv")
    assert entropy.steps.tolist() == [200, 400, 600]
    histogram = np.bincount(cell_of(goals), minlength=100)
    assert entropy.values[-1] == pytest.approx(scipy.stats.entropy(histogram), abs=1e-6)


def test_without_stop_at_success_the_run_makes_its_budget_and_records_when_it_solved(tmp_path):
    run([*POINTMAZE, "train.total_steps=800", f"hydra.run.dir={tmp_path}/run"], tmp_path)
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert (summary["end"], summary["solved_at"], summary["env_steps"]) == ("budget", 600, 800)


def test_cell_entropy_is_recounted_once_the_ring_overwrites_goals():
    from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

    from torchrl_mega.training import CellsReached

    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(4))
    cells = CellsReached()

    def extend(*xy):
        rb.extend(TensorDict({("next", "achieved_goal"): torch.tensor(xy, dtype=torch.float32)}, [len(xy)]))

    extend([0.0, 0.0], [1.0, 0.0])
    assert cells(rb) == {"cells_reached": 2.0, "cell_entropy": pytest.approx(np.log(2))}
    extend([2.0, 0.0], [2.0, 0.0], [2.0, 0.0], [2.0, 0.0])  # the ring now holds cell 2 only
    assert cells(rb) == {"cells_reached": 3.0, "cell_entropy": 0.0}  # reached cells stay counted


def test_fetch_runs_log_no_cells(tmp_path):
    cfg = compose_config("env=fetch_reach")
    from torchrl_mega.training import exploration_metrics

    assert exploration_metrics(cfg)(None) == {}


def test_logged_speed_counts_only_the_steps_since_the_last_log():
    # a resumed run's first log comes at env step 500,100 after 100 steps: the speed is of those 100
    stats = EpisodeStats()
    done = torch.zeros(4, 25, 1, dtype=torch.bool)
    stats.add_batch(TensorDict({("next", "done"): done}, [4, 25]))
    time.sleep(0.05)
    speed = stats.flush(500_100)["env_steps_per_s"]
    assert speed < 100 / 0.05
