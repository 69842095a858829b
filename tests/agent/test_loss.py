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


@pytest.mark.parametrize("cls", [GoalDDPGLoss, GoalTD3Loss])
def test_reduction_and_priority_weights_as_torchrls_losses(cls):
    torch.manual_seed(0)
    actor, critic, _ = make_actor_critic(3, 2, 2, 1.0, hidden=(16,))
    data = batch(32)
    loss = cls(actor, critic)  # one instance: TD3 draws its second critic afresh per instance
    actor_mean, _ = loss.actor_loss(data)
    loss.reduction = "none"
    actor_each, _ = loss.actor_loss(data)
    assert actor_each.shape == (32,)  # one value per sample, the penalty included
    torch.testing.assert_close(actor_each.mean(), actor_mean)
    critic_each, _ = loss.critic_loss(data)
    assert critic_each.shape[-1] == 32
    loss.reduction = "mean"
    assert cls(actor, critic, reduction="sum").reduction == "sum"
    # priority weights (what a PrioritizedSampler's buffer writes) weight both losses: weight 1 on sample 0
    # only gives sample 0's loss
    weighted = data.clone()
    weighted["priority_weight"] = torch.zeros(32)
    weighted["priority_weight"][0] = 1.0
    actor_w, _ = loss.actor_loss(weighted)
    torch.testing.assert_close(actor_w, actor_each[0], rtol=1e-4, atol=1e-5)


def test_make_value_estimator_honours_value_type():
    from torchrl.objectives.utils import ValueEstimators

    actor, critic, _ = make_actor_critic(3, 2, 2, 1.0, hidden=(16,))
    loss = GoalDDPGLoss(actor, critic, gamma=0.9)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=0.5)
    assert (
        loss.gamma == 0.5
        and loss.min_return == -2.0
        and isinstance(loss.value_estimator, ClippedTD0Estimator)
    )
    with pytest.raises(NotImplementedError, match="TD\\(0\\)"):
        loss.make_value_estimator(ValueEstimators.TDLambda)
    with pytest.raises(TypeError, match="gamma only"):
        loss.make_value_estimator(lmbda=0.9)
