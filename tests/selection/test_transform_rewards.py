"""GoalSelectionTransform's output is consistent by itself: the reward is the behavioural goal's, a reward_fn
in another convention and a missing entry are one-line errors."""

import pytest
import torch
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import SerialEnv

from torchrl_mega.envs import GoalEnvReward, make_torchrl_goal_env
from torchrl_mega.keys import GoalKeys
from torchrl_mega.replay import RFAABSampler, RFAABWriter
from torchrl_mega.selection import EnvGoalSelector, GoalSelectionTransform, GoalSelector


class StartSelector(GoalSelector):
    """Pursues the goal achieved at the episode's start: reached until the gripper moves away."""

    def select(self, observation, desired_goal, achieved_goal, **kwargs):
        return achieved_goal.clone()


def test_a_plain_torchrl_buffer_stores_the_behavioural_goals_reward():
    reward_fn = GoalEnvReward("FetchReach-v4")
    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10_000), batch_size=256)
    env = SerialEnv(2, lambda: make_torchrl_goal_env("FetchReach-v4"))
    env = env.append_transform(GoalSelectionTransform(StartSelector(), reward_fn))
    env.set_seed(0)
    for _ in range(2):
        rb.extend(env.rollout(50, break_when_any_done=False).reshape(-1))
    data = rb[:]
    assert not bool((data["desired_goal"] == data["env_goal"]).all())
    expected = reward_fn(data["next", "achieved_goal"], data["desired_goal"])
    assert torch.equal(data["next", "reward"], expected)
    assert torch.equal(data["next", "goal_reached"], expected == 0) and bool(
        data["next", "goal_reached"].any()
    )
    # the env's own reward is still there to compute, from its goal
    env_reward = reward_fn(data["next", "achieved_goal"], data["next", "env_goal"])
    assert not torch.equal(env_reward, expected)


def test_a_maze_with_0_1_rewards_stores_minus_1_0():
    env = make_torchrl_goal_env("PointMaze_UMaze-v3", max_episode_steps=20)
    reward_fn = GoalEnvReward("PointMaze_UMaze-v3")
    td = env.append_transform(GoalSelectionTransform(EnvGoalSelector(), reward_fn)).rollout(20)
    assert set(td["next", "reward"].unique().tolist()) <= {-1.0, 0.0}
    assert torch.equal(td["next", "reward"], reward_fn(td["next", "achieved_goal"], td["desired_goal"]))


def reached_0_1(achieved, goal):  # the env's 0 / 1 convention, hand-written
    return ((achieved - goal).norm(dim=-1, keepdim=True) <= 0.05).float()


def test_a_0_1_reward_fn_is_a_clear_error():
    env = SerialEnv(2, lambda: make_torchrl_goal_env("FetchReach-v4"))
    env = env.append_transform(GoalSelectionTransform(EnvGoalSelector(), reached_0_1))
    with pytest.raises(ValueError, match=r"reward_fn gives 1.0 for an achieved goal and 0.0 .*GoalEnvReward"):
        env.rollout(3)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(1_000),
        writer=RFAABWriter(),
        sampler=RFAABSampler("rfaab_1_4_3_1_1", reached_0_1, terminate_on_success=True),
        batch_size=32,
    )
    rb.extend(
        SerialEnv(2, lambda: make_torchrl_goal_env("FetchReach-v4")).rollout(50, break_when_any_done=False)
    )
    with pytest.raises(ValueError, match=r"reward_fn gives 1.0 for an achieved goal .*success_reward"):
        rb.sample()


def test_components_built_without_the_pipelines_keys_name_the_entry_and_the_argument():
    keys = GoalKeys(observation="obs", desired_goal=("goals", "desired"))
    env = SerialEnv(2, lambda: make_torchrl_goal_env("FetchReach-v4", keys=keys))
    reward_fn = GoalEnvReward("FetchReach-v4")
    with pytest.raises(
        KeyError, match=r"GoalSelectionTransform: no entry 'desired_goal' .*goal_key=.*keys=GoalKeys"
    ):
        env.append_transform(GoalSelectionTransform(EnvGoalSelector(), reward_fn)).rollout(3)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(1_000),
        writer=RFAABWriter(keys=keys),
        sampler=RFAABSampler("rfaab_1_4_3_1_1", reward_fn),  # keys= forgotten
        batch_size=32,
    )
    rb.extend(SerialEnv(2, lambda: make_torchrl_goal_env("FetchReach-v4", keys=keys)).rollout(50))
    with pytest.raises(KeyError, match=r"RFAABSampler: no entry 'desired_goal' .*goal_key=.*keys=GoalKeys"):
        rb.sample()
    renamed_done = TensorDictReplayBuffer(
        storage=LazyTensorStorage(100), writer=RFAABWriter(keys=keys.replace(done="end"))
    )
    with pytest.raises(KeyError, match=r"RFAABWriter: no entry \('next', 'end'\) .*done_key="):
        renamed_done.extend(env.rollout(3))


def test_a_three_argument_or_numpy_reward_fn_is_a_one_line_error():
    def compute_reward(achieved_goal, goal, info):  # gymnasium's signature
        return reached_0_1(achieved_goal, goal) - 1

    with pytest.raises(TypeError, match=r"GoalSelectionTransform: reward_fn\(achieved_goal, goal, info\)"):
        GoalSelectionTransform(EnvGoalSelector(), compute_reward)
    env = SerialEnv(2, lambda: make_torchrl_goal_env("FetchReach-v4"))
    numpy_reward = lambda ag, g: (reached_0_1(ag, g) - 1).numpy()  # noqa: E731
    env = env.append_transform(GoalSelectionTransform(EnvGoalSelector(), numpy_reward))
    with pytest.raises(TypeError, match=r"reward_fn returned a numpy.ndarray, not a torch.Tensor"):
        env.rollout(3)
