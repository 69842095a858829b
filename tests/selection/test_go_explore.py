"""GoExploreTransform: bonus = step * achieved count, reset with the episode, read by the epsilon module."""

import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_mega.agent import EpsilonRandomModule
from torchrl_mega.selection import EnvGoalSelector, GoExploreTransform

from .conftest import make_train_env


def test_bonus_is_step_times_count():
    t = GoExploreTransform(0.01)  # Antmaze's step
    td = TensorDict({"goal_reached_count": torch.tensor([[0], [1], [7]])}, [3])
    assert torch.allclose(t._call(td)["epsilon_bonus"], torch.tensor([[0.0], [0.01], [0.07]]))
    with pytest.raises(ValueError):
        GoExploreTransform(-0.1)


def test_in_env_bonus_starts_at_zero_and_has_a_spec(reward_fn):
    env = make_train_env(EnvGoalSelector(), reward_fn, (5, 5), transforms=[GoExploreTransform(0.1)])
    spec = env.observation_spec["epsilon_bonus"]
    assert spec.shape == (2, 1) and spec.dtype == torch.float32
    td = env.reset()
    assert bool((td["epsilon_bonus"] == 0).all())


def test_bonus_drives_per_env_random_actions():
    # what the exploration policy does with the bonus: an env with bonus 0.9 + eps 0.1 acts at random
    module = EpsilonRandomModule(Bounded(-1, 1, (2,)), eps=0.1)
    count = torch.tensor([[0], [9]])
    td = GoExploreTransform(0.1)._call(TensorDict({"goal_reached_count": count}, [2]))
    replaced = torch.zeros(2)
    with set_exploration_type(ExplorationType.RANDOM):
        for _ in range(200):
            td.set("action", torch.zeros(2, 2))
            replaced += (module(td)["action"] != 0).any(-1).float()
    assert replaced[1] == 200  # epsilon 1.0
    assert 5 <= replaced[0] <= 40  # epsilon 0.1: about 20 of 200
