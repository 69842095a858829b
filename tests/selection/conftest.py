"""Real pieces for the selection tests: PointMaze envs, a replay buffer filled by them, a small agent."""

from __future__ import annotations

from functools import partial

import pytest
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import SerialEnv, TransformedEnv

from torchrl_mega.agent import GoalConditionedAgent, GoalDDPGLoss, make_actor_critic
from torchrl_mega.envs import GoalEnvReward, make_torchrl_goal_env
from torchrl_mega.replay import RFAABSampler, RFAABWriter
from torchrl_mega.selection import EnvGoalSelector, GoalSelectionTransform

ENV_ID = "torchrl_mega/PointMaze-v0"
OBS_DIM = GOAL_DIM = 2
MAX_ACTION = 0.95


@pytest.fixture(scope="session")
def reward_fn() -> GoalEnvReward:
    return GoalEnvReward(ENV_ID)


def make_train_env(selector, reward_fn, lengths=(50, 50), transforms=()) -> TransformedEnv:
    """PointMaze envs (one per entry of ``lengths``, its episode length) with the goal-selection transform."""
    makers = [partial(make_torchrl_goal_env, ENV_ID, max_episode_steps=int(t)) for t in lengths]
    env = TransformedEnv(SerialEnv(len(makers), makers), GoalSelectionTransform(selector, reward_fn))
    for t in transforms:
        env.append_transform(t)
    return env


def make_replay(reward_fn, capacity: int = 10_000) -> TensorDictReplayBuffer:
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(capacity),
        writer=RFAABWriter(),
        sampler=RFAABSampler("rfaab_1_4_3_1_1", reward_fn, terminate_on_success=True),
        batch_size=64,
    )


def fill(replay: TensorDictReplayBuffer, env, steps: int) -> None:
    """Random-action rollouts of ``env`` written to ``replay`` (episodes end every 50 steps)."""
    env.set_seed(0)
    replay.extend(env.rollout(steps, break_when_any_done=False))


@pytest.fixture(scope="module")
def pointmaze_replay(reward_fn) -> TensorDictReplayBuffer:
    """800 PointMaze transitions (16 random-action episodes of 2 envs) in the real rfaab replay buffer."""
    replay = make_replay(reward_fn)
    fill(replay, make_train_env(EnvGoalSelector(), reward_fn), 400)
    return replay


def make_agent(hidden=(32, 32), gamma: float = 0.98) -> GoalConditionedAgent:
    actor, critic, normalizer = make_actor_critic(OBS_DIM, GOAL_DIM, 2, MAX_ACTION, hidden=hidden)
    loss = GoalDDPGLoss(actor, critic, gamma=gamma, max_action=MAX_ACTION)
    return GoalConditionedAgent(actor, critic, normalizer, loss)


@pytest.fixture
def agent() -> GoalConditionedAgent:
    return make_agent()
