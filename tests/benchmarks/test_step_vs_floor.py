"""benchmarks/step_vs_floor.py: the floor computes what our agent does, so ratios compare like for like."""

import pytest
import torch

from torchrl_mega.agent import GoalConditionedAgent, GoalDDPGLoss, make_actor_critic

from .test_toy_entropy_gain import load_script


@pytest.mark.parametrize("order", ["sequential", "joint"])
def test_the_floor_is_the_same_update_as_ours(order):
    module = load_script("step_vs_floor")
    torch.manual_seed(0)
    obs, goal, act, max_action, hidden, batch = 3, 2, 2, 0.95, (16, 16), 64
    actor, critic, normalizer = make_actor_critic(obs, goal, act, max_action, hidden=hidden)
    loss = GoalDDPGLoss(actor, critic, max_action=max_action)
    agent = GoalConditionedAgent(actor, critic, normalizer, loss, update_order=order)
    bare = module.BareDDPG(obs, goal, act, max_action, hidden, 0.98, "cpu", sequential=order == "sequential")
    bare.actor.load_state_dict(actor.module.net.state_dict())
    bare.critic.load_state_dict(critic.module.net.state_dict())
    bare.target_actor.load_state_dict(actor.module.net.state_dict())
    bare.target_critic.load_state_dict(critic.module.net.state_dict())
    x = torch.randn(batch, obs + goal)
    torch.testing.assert_close(bare._x(x[:, :obs], x[:, obs:]), normalizer(x))  # a fresh normaliser's map
    o, g, o2, g2 = (
        torch.randn(batch, obs),
        torch.randn(batch, goal),
        torch.randn(batch, obs),
        torch.randn(batch, goal),
    )
    a = torch.rand(batch, act) * 2 - 1
    r = -torch.ones(batch, 1)
    done = torch.zeros(batch, 1, dtype=torch.bool)
    td = module.as_batch(o, g, a, r, o2, g2, done)
    for _ in range(3):  # the same losses and the same parameters, step after step
        ours = agent.update(td.clone())["loss_critic"]
        floor = bare.update(o, g, a, r, o2, g2, done)
        torch.testing.assert_close(floor, ours, rtol=1e-4, atol=1e-6)
    for name, p in actor.module.net.state_dict().items():
        torch.testing.assert_close(bare.actor.state_dict()[name], p, rtol=1e-4, atol=1e-6)
    assert set(module.SETTINGS) >= {"issue", "paper_pointmaze", "paper_fetch_stack2"}
    assert module.extra_overrides("now, agent.update_order=joint") == ["agent.update_order=joint"]


def test_repeated_runs_are_summarised_by_their_medians():
    module = load_script("step_vs_floor")
    runs = [
        {"ms_per_step": 10.0, "env": 0.1},
        {"ms_per_step": 30.0, "env": 0.3},
        {"ms_per_step": 12.0, "env": 0.2},
    ]
    assert module.medians(runs) == {"ms_per_step": 12.0, "env": 0.2}
