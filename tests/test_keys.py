"""One GoalKeys layout, passed once as keys=, drives a whole pipeline: env, transform, selector, networks."""

from __future__ import annotations

import pytest
import torch
from tensordict import TensorDictBase
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import TransformedEnv

from tests.selection.test_layout_keys import KEYS  # one renamed layout for every layout test
from torchrl_mega.agent import GoalConditionedAgent, GoalDDPGLoss, make_actor_critic
from torchrl_mega.density import KDEDensity
from torchrl_mega.envs import BatchedPointMazeEnv, GoalEnvReward
from torchrl_mega.envs.goal_env import goal_keys_from_env, rename_goal_keys
from torchrl_mega.keys import DEFAULT_KEYS, GoalKeys
from torchrl_mega.selection import (
    EnvGoalSelector,
    GoalSelectionTransform,
    OMEGASelector,
    QCutoff,
    ReplayDensity,
)
from torchrl_mega.training.metrics import desired_goal_coverage

# today's spelling of the same layout: one argument per key and component
PER_KEY = {
    "transform": {
        "observation_key": "obs",
        "achieved_goal_key": ("goals", "achieved"),
        "goal_key": ("goals", "desired"),
        "env_goal_key": ("goals", "env"),
    },
    "density": {"key": ("next", "goals", "achieved")},
    "selector": {"candidate_key": ("next", "goals", "achieved"), "env_goal_key": ("goals", "env")},
    "networks": {"observation_key": "obs", "goal_key": ("goals", "desired")},
}
STEPS = 40


@pytest.fixture(scope="module")
def reward_fn() -> GoalEnvReward:
    return GoalEnvReward("torchrl_mega/PointMaze-v0")


def make_env(selector, reward_fn, transform_kwargs) -> TransformedEnv:
    env = BatchedPointMazeEnv(3, max_episode_steps=10, seed=0).append_transform(rename_goal_keys(KEYS))
    return env.append_transform(GoalSelectionTransform(selector, reward_fn, **transform_kwargs))


def run_pipeline(reward_fn, use_keys: bool) -> tuple[TensorDictBase, OMEGASelector]:
    """Warm-up episodes into a buffer, then OMEGA (density, cutoff on the agent's Q) drives the actor."""
    kw = {name: {"keys": KEYS} if use_keys else args for name, args in PER_KEY.items()}
    torch.manual_seed(0)
    actor, critic, normalizer = make_actor_critic(2, 2, 2, 0.95, hidden=(16,), **kw["networks"])
    agent = GoalConditionedAgent(actor, critic, normalizer, GoalDDPGLoss(actor, critic, max_action=0.95))
    replay = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
    replay.extend(make_env(EnvGoalSelector(), reward_fn, kw["transform"]).rollout(STEPS, actor).reshape(-1))
    density = ReplayDensity(KDEDensity(), replay, fit_samples=200, **kw["density"])
    selector = OMEGASelector(
        replay,
        agent,
        density=density,
        cutoff=QCutoff(gamma=0.98, horizon=10),
        num_candidates=20,
        kl_every=1,
        kl_samples=100,
        **kw["selector"],
    )
    selector.optimization_step(1)  # fits the density and OMEGA's alpha from the env goals at ("goals", "env")
    td = make_env(selector, reward_fn, kw["transform"]).rollout(STEPS, actor, break_when_any_done=False)
    return td, selector


def test_keys_once_gives_what_per_key_arguments_give(reward_fn):
    with_keys, selector = run_pipeline(reward_fn, use_keys=True)
    per_key, reference = run_pipeline(reward_fn, use_keys=False)
    assert set(with_keys.keys(True, True)) == set(per_key.keys(True, True))
    for key in per_key.keys(True, True):
        torch.testing.assert_close(with_keys[key], per_key[key], rtol=0, atol=0, msg=str(key))
    assert selector.metrics() == reference.metrics()
    assert float(selector.alpha) > 0  # alpha was fitted: the env goals were found under the layout's key
    # the layout is what the pipeline wrote: no default-named goal entries
    for key in (KEYS.desired_goal, KEYS.env_goal, KEYS.next("achieved_goal"), ("next", KEYS.observation)):
        assert key in with_keys.keys(True, True)
    assert not {"observation", "desired_goal", "achieved_goal", "env_goal"} & set(with_keys.keys())
    # behavioural goals were selected (some differ from the env's), and the actor read them
    assert not bool((with_keys[KEYS.desired_goal] == with_keys[KEYS.env_goal]).all())


def test_the_layout_is_read_back_from_the_env(reward_fn):
    nested = GoalKeys(
        *(("agent", name) for name in ("observation", "achieved_goal", "desired_goal", "env_goal"))
    )
    env = BatchedPointMazeEnv(2, seed=0).append_transform(rename_goal_keys(nested))
    keys = goal_keys_from_env(env, env_goal=nested.env_goal)  # no env writes env_goal: say where it goes
    assert keys == nested
    env.append_transform(GoalSelectionTransform(EnvGoalSelector(), reward_fn, keys=keys))
    assert goal_keys_from_env(env) == nested  # now the transform's entry is in the spec
    td = env.rollout(3)
    assert bool((td["agent", "env_goal"] == td["agent", "desired_goal"]).all())


def test_coverage_reads_the_layout(reward_fn):
    td, _ = run_pipeline(reward_fn, use_keys=True)
    replay = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
    replay.extend(td.reshape(-1))
    torch.manual_seed(1)
    coverage = desired_goal_coverage(replay, reward_fn, num_desired=50, keys=KEYS)
    renamed = td.reshape(-1).select(KEYS.env_goal, KEYS.next("achieved_goal"))
    default = replay.__class__(storage=LazyTensorStorage(1000))
    default.extend(
        renamed.rename_key_(KEYS.env_goal, "env_goal").rename_key_(
            KEYS.next("achieved_goal"), DEFAULT_KEYS.next("achieved_goal")
        )
    )
    torch.manual_seed(1)
    assert coverage == desired_goal_coverage(default, reward_fn, num_desired=50)
    # an explicit key wins over the layout: the behavioural goals instead of the env's
    torch.manual_seed(1)
    behavioural = desired_goal_coverage(
        replay, reward_fn, num_desired=50, keys=KEYS, env_goal_key=KEYS.desired_goal
    )
    torch.manual_seed(1)
    assert behavioural == desired_goal_coverage(
        replay, reward_fn, num_desired=50, keys=KEYS.replace(env_goal=KEYS.desired_goal)
    )
