"""The base agent as the reference implementation runs it: update order, critic input, TD3, normaliser."""

import copy

import numpy as np
import pytest
import torch
from tensordict import TensorDict
from torchrl.data import Bounded
from torchrl.envs.utils import ExplorationType, set_exploration_type

from tests.agent.test_loss import batch
from torchrl_mega.agent import (
    GoalConditionedAgent,
    GoalDDPGLoss,
    GoalTD3Loss,
    ObsGoalNormalizer,
    make_actor_critic,
)


def make(kind="ddpg", max_action=1.0, **kwargs):
    torch.manual_seed(0)
    actor, critic, norm = make_actor_critic(3, 2, 2, max_action, hidden=(16, 16))
    if kind == "ddpg":
        loss = GoalDDPGLoss(actor, critic, max_action=max_action)
        return GoalConditionedAgent(actor, critic, norm, loss, fused=False, **kwargs)
    loss = GoalTD3Loss(actor, critic, max_action=max_action, policy_noise=0.0)
    return GoalConditionedAgent(actor, critic, norm, loss, fused=False, policy_delay=1, **kwargs)


def clip(params, value=5.0):
    torch.nn.utils.clip_grad_value_(params, value, foreach=True)


@pytest.mark.parametrize("kind", ["ddpg", "td3"])
def test_the_critic_steps_first_and_the_actor_trains_against_the_updated_critic(kind):
    agent = make(kind)
    manual = copy.deepcopy(agent)
    for _ in range(3):
        data = batch()
        agent.update(data.clone())
        # the reference's order, written out: critic loss, backward, clip, step; then the actor loss
        critic_loss, _ = manual.loss.critic_loss(data.clone())
        manual.critic_optim.zero_grad()
        critic_loss.backward()
        clip(manual.critic_params)
        manual.critic_optim.step()
        actor_loss, _ = manual.loss.actor_loss(data.clone())
        manual.actor_optim.zero_grad()
        actor_loss.backward()
        clip(manual.actor_params)
        manual.actor_optim.step()
    mine, theirs = agent.actor_params + agent.critic_params, manual.actor_params + manual.critic_params
    for p, q in zip(mine, theirs, strict=True):
        assert torch.equal(p, q)


def test_the_joint_order_is_an_option_and_differs():
    sequential, joint = make(), make(update_order="joint")
    for _ in range(3):
        data = batch()
        sequential.update(data.clone())
        joint.update(data.clone())
    assert all(torch.equal(p, q) for p, q in zip(sequential.critic_params, joint.critic_params, strict=True))
    assert not all(
        torch.equal(p, q) for p, q in zip(sequential.actor_params, joint.actor_params, strict=True)
    )
    with pytest.raises(ValueError, match="update_order"):
        make(update_order="backwards")


def test_the_critic_reads_the_raw_action():
    actor, critic, norm = make_actor_critic(3, 2, 2, 2.0, hidden=(16,))
    obs, goal, action = torch.randn(5, 3), torch.randn(5, 2), torch.rand(5, 2) * 4 - 2
    module = critic.module
    expected = module.net(torch.cat([norm(torch.cat([obs, goal], -1)), action], -1))
    assert torch.equal(module(obs, goal, action), expected)


def test_td3_reference_target_action_comes_from_the_online_actor():
    agent = make("td3")
    for _ in range(5):  # the online actor moves away from its initial weights
        agent.update(batch())
    loss = agent.loss
    assert "target_actor_network_params" not in dict(loss.named_children())
    data = batch()
    _, info = loss.critic_loss(data.clone())
    with torch.no_grad():
        nxt = data["next"]
        action = agent.actor.module(nxt["observation"], nxt["desired_goal"])  # online, no noise (0 here)
        qs = []
        for i in range(2):
            with loss.target_qvalue_network_params[i].to_module(loss.qvalue_network):
                qs.append(loss.qvalue_network.module(nxt["observation"], nxt["desired_goal"], action))
        target = (nxt["reward"] + 0.98 * torch.minimum(*qs)).clamp(-50, 0).squeeze(-1)
    torch.testing.assert_close(info["target_value"], target)


def test_td3_reference_actor_loss_is_minus_the_smaller_q():
    agent = make("td3")
    for _ in range(5):
        agent.update(batch())
    loss, data = agent.loss, batch()
    actor_loss, _ = loss.actor_loss(data)
    with torch.no_grad():
        action = agent.actor.module(data["observation"], data["desired_goal"])
        qs = []
        for i in range(2):
            with loss.qvalue_network_params[i].to_module(loss.qvalue_network):
                qs.append(loss.qvalue_network.module(data["observation"], data["desired_goal"], action))
        expected = (-torch.minimum(*qs).squeeze(-1) + 0.1 * action.pow(2).mean(-1)).mean()
    torch.testing.assert_close(actor_loss, expected)
    # TorchRL's convention stays an option: a target actor and -Q1
    torchrl = GoalTD3Loss(*make_actor_critic(3, 2, 2, 1.0, hidden=(16,))[:2], convention="torchrl")
    assert "target_actor_network_params" in dict(torchrl.named_children())


def test_the_normaliser_statistics_start_from_the_references_prior():
    # the reference's running statistics: mean 0, variance 1 of weight 1e-4, merged with every batch
    x = np.random.default_rng(0).normal(1.0, 3.0, (1000, 2))
    x[:, 1] = 0.42  # a coordinate the env never varies
    norm = ObsGoalNormalizer(2, prior_count=1e-4)
    mean, var, count = np.zeros(2), np.ones(2), 1e-4
    for part in (x[:300], x[300:]):
        norm.update(torch.tensor(part))
        delta, total = part.mean(0) - mean, count + len(part)
        m2 = var * count + part.var(0) * len(part) + delta**2 * count * len(part) / total
        mean, var, count = mean + delta * len(part) / total, m2 / total, total
    np.testing.assert_allclose(norm._mean32.numpy(), mean, rtol=1e-6)
    np.testing.assert_allclose(norm.std.numpy(), np.sqrt(var + 1e-8), rtol=1e-5)


def test_the_exploration_policy_updates_the_normaliser_before_the_actor_acts():
    agent = make()
    policy = agent.exploration_policy(Bounded(-1, 1, (2,)), noise=0.0, eps=0.0)
    td = TensorDict({"observation": torch.randn(4, 3) * 5 + 2, "desired_goal": torch.randn(4, 2)}, [4])
    with set_exploration_type(ExplorationType.RANDOM):
        action = policy(td.clone())["action"]
    assert int(agent.normalizer.count) == 4  # these four states, before the actor normalised them
    torch.testing.assert_close(action, agent.actor(td.clone())["action"])
    agent.actor(td.clone())  # greedy and Q-value paths never update
    assert int(agent.normalizer.count) == 4
