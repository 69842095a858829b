"""The goal-key layout of TorchRL envs: made to order (make_torchrl_goal_env(keys=)), read off the specs."""

from __future__ import annotations

import pytest
import torch
from torchrl.envs import RenameTransform
from torchrl.envs.utils import check_env_specs

from torchrl_mega.envs import BatchedPointMazeEnv, make_torchrl_goal_env
from torchrl_mega.envs.goal_env import goal_keys_from_env, rename_goal_keys
from torchrl_mega.keys import DEFAULT_KEYS, GoalKeys

ENV_ID = "torchrl_mega/PointMaze-v0"
NESTED = GoalKeys(
    observation=("agent", "observation"),
    achieved_goal=("agent", "achieved_goal"),
    desired_goal=("agent", "desired_goal"),
)


def test_the_default_layout_is_found():
    assert goal_keys_from_env(BatchedPointMazeEnv(2)) == DEFAULT_KEYS
    assert goal_keys_from_env(make_torchrl_goal_env(ENV_ID)) == DEFAULT_KEYS


def test_make_torchrl_goal_env_renames_to_the_layout_and_it_reads_back():
    env = make_torchrl_goal_env(ENV_ID, keys=NESTED, max_episode_steps=5)
    check_env_specs(env)
    assert goal_keys_from_env(env) == NESTED
    td = env.rollout(3)
    assert td["next", "agent", "achieved_goal"].shape == (3, 2)
    assert not {"observation", "achieved_goal", "desired_goal"} & set(td.keys())


def test_every_renamed_entry_action_included_reaches_the_env():
    keys = GoalKeys(
        observation="obs", action="act", reward=("out", "r"), done=("out", "done"), terminated="stop"
    )
    env = BatchedPointMazeEnv(2, seed=0).append_transform(rename_goal_keys(keys))
    check_env_specs(env)
    assert (env.action_keys, env.reward_keys) == (["act"], [("out", "r")])
    # the action and reward (the only ones) and ("out", "done") are found; "obs" and "stop" must be named
    assert goal_keys_from_env(env, observation="obs", terminated="stop") == keys
    td = env.reset()
    td["act"] = torch.full((2, 2), 0.5)
    moved = env.step(td)["next", "obs"] - td["obs"]
    torch.testing.assert_close(moved, torch.full((2, 2), 0.5))  # the renamed action drove the maze


def test_a_renamed_entry_it_cannot_find_is_a_one_line_error_naming_keys():
    keys = GoalKeys(achieved_goal=("goals", "achieved"))
    env = BatchedPointMazeEnv(2).append_transform(rename_goal_keys(keys))
    with pytest.raises(ValueError, match=r"achieved_goal entry \(no entry named 'achieved_goal'") as err:
        goal_keys_from_env(env)
    assert "keys=GoalKeys(achieved_goal=...)" in str(err.value) and "\n" not in str(err.value)
    assert goal_keys_from_env(env, achieved_goal=("goals", "achieved")) == keys  # an override resolves it


def test_two_entries_of_the_name_are_ambiguous():
    env = BatchedPointMazeEnv(2).append_transform(
        RenameTransform(["achieved_goal"], [("agent", "achieved_goal")], create_copy=True)
    )
    with pytest.raises(
        ValueError, match=r"several entries named 'achieved_goal'.*keys=GoalKeys\(achieved_goal"
    ):
        goal_keys_from_env(env)
    assert goal_keys_from_env(env, achieved_goal="achieved_goal") == DEFAULT_KEYS


def test_unknown_overrides_are_refused():
    with pytest.raises(TypeError, match="the GoalKeys fields are"):
        goal_keys_from_env(BatchedPointMazeEnv(1), goal="desired_goal")
