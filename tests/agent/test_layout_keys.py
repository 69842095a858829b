"""keys=: the actor, the critic and the exploration module read a renamed GoalKeys layout."""

from __future__ import annotations

import torch
from tensordict.nn import TensorDictSequential
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_mega.agent import EpsilonRandomModule, make_actor_critic
from torchrl_mega.envs import BatchedPointMazeEnv
from torchrl_mega.envs.goal_env import rename_goal_keys
from torchrl_mega.keys import GoalKeys

KEYS = GoalKeys(observation="obs", desired_goal=("goals", "desired"), action="act")


def renamed_env() -> BatchedPointMazeEnv:
    return BatchedPointMazeEnv(3, max_episode_steps=5, seed=0).append_transform(rename_goal_keys(KEYS))


def networks(**kwargs):
    torch.manual_seed(0)
    return make_actor_critic(2, 2, 2, 0.95, hidden=(16,), **kwargs)


def test_actor_and_critic_with_keys_act_as_with_per_key_arguments():
    actor, critic, _ = networks(keys=KEYS)
    ref_actor, ref_critic, _ = networks(
        observation_key="obs", goal_key=("goals", "desired"), action_key="act"
    )
    assert (actor.in_keys, actor.out_keys) == (ref_actor.in_keys, ref_actor.out_keys)
    assert critic.in_keys == ["obs", ("goals", "desired"), "act"]
    td = renamed_env().rollout(6, actor, break_when_any_done=False)  # the actor drives the renamed env
    ref = renamed_env().rollout(6, ref_actor, break_when_any_done=False)
    torch.testing.assert_close(td["act"], ref["act"], rtol=0, atol=0)
    torch.testing.assert_close(critic(td)["state_action_value"], ref_critic(ref)["state_action_value"])
    assert bool(td["act"].abs().gt(0).any())


def test_an_explicit_key_wins_and_the_default_layout_is_unchanged():
    actor, critic, _ = networks(keys=KEYS, goal_key="goal")
    assert actor.in_keys == ["obs", "goal"] and actor.out_keys == ["act"]
    actor, critic, _ = networks()
    assert actor.in_keys == ["observation", "desired_goal"] and actor.out_keys == ["action"]
    assert critic.in_keys == ["observation", "desired_goal", "action"]
    assert critic.out_keys == ["state_action_value"]


def test_exploration_replaces_the_layouts_action():
    env = renamed_env()
    actor, _, _ = networks(keys=KEYS)
    explore = EpsilonRandomModule(env.full_action_spec, eps=1.0, keys=KEYS)
    assert explore.action_key == "act"
    assert EpsilonRandomModule(env.full_action_spec, keys=KEYS, action_key="other").action_key == "other"
    assert EpsilonRandomModule(env.full_action_spec).action_key == "action"
    with set_exploration_type(ExplorationType.RANDOM):
        td = env.rollout(4, TensorDictSequential(actor, explore), break_when_any_done=False)
    greedy = actor(td.clone())["act"]
    assert not torch.equal(td["act"], greedy)  # eps = 1: every action replaced by a random one
    assert bool(td["act"].abs().le(0.95).all())  # drawn from the action spec
