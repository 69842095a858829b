import pytest
import torch
from tensordict import TensorDict

from torchrl_mega.agent import ClippedTD0Estimator, GoalDDPGLoss, GoalTD3Loss, make_actor_critic


def batch(B=64, reward=-1.0, terminated=False):
    return TensorDict(
        {
            "observation": torch.randn(B, 3),
            "desired_goal": torch.randn(B, 2),
            "action": torch.rand(B, 2) * 2 - 1,
            "next": {
                "observation": torch.randn(B, 3),
                "desired_goal": torch.randn(B, 2),
                "reward": torch.full((B, 1), reward),
                "done": torch.full((B, 1), terminated),
                "terminated": torch.full((B, 1), terminated),
            },
        },
        [B],
    )


@pytest.mark.parametrize("cls", [GoalDDPGLoss, GoalTD3Loss])
def test_targets_are_clipped_to_the_return_range(cls):
    actor, critic, _ = make_actor_critic(3, 2, 2, 1.0, hidden=(16,))
    loss = cls(actor, critic, gamma=0.9)
    assert isinstance(loss.value_estimator, ClippedTD0Estimator)
    params = loss.target_value_network_params if cls is GoalDDPGLoss else loss.target_qvalue_network_params
    head = [k for k in params.keys(True, True) if k[-1] == "bias"][-1]
    for value, expected in ((+1e3, 0.0), (-1e3, -10.0)):  # target critic output forced far out of range
        params.set(head, torch.full_like(params.get(head), value))
        _, info = loss.critic_loss(batch())
        assert torch.allclose(info["target_value"], torch.full_like(info["target_value"], expected))
    unclipped = cls(actor, critic, gamma=0.9, clip_target=False)
    params = (
        unclipped.target_value_network_params
        if cls is GoalDDPGLoss
        else unclipped.target_qvalue_network_params
    )
    params.set(head, torch.full_like(params.get(head), 1e3))
    _, info = unclipped.critic_loss(batch())
    assert (info["target_value"] > 100).all()


def test_terminal_transitions_do_not_bootstrap():
    actor, critic, _ = make_actor_critic(3, 2, 2, 1.0, hidden=(16,))
    loss = GoalDDPGLoss(actor, critic, gamma=0.9)
    _, info = loss.critic_loss(batch(reward=0.0, terminated=True))
    assert torch.equal(info["target_value"], torch.zeros_like(info["target_value"]))


@pytest.mark.parametrize("cls", [GoalDDPGLoss, GoalTD3Loss])
def test_action_l2_penalty_on_unscaled_actions(cls):
    actor, critic, _ = make_actor_critic(3, 2, 2, 4.0, hidden=(16,))
    loss = cls(actor, critic, gamma=0.98, action_l2=0.1, max_action=4.0)
    td = batch()
    _, info = loss.actor_loss(td)
    action = actor(td.clone())["action"]
    assert torch.allclose(info["action_penalty"], 0.1 * (action / 4.0).pow(2).mean())
    with_penalty, _ = loss.actor_loss(td)
    loss.action_l2 = 0.0
    total, _ = loss.actor_loss(td)
    assert torch.allclose(with_penalty - total, info["action_penalty"], atol=1e-6)
