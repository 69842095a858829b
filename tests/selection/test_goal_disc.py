"""GoalDisc: the discriminator learns, the selection is |D - 0.5| minimal, cadence, episodes, state."""

import pytest
import torch
from torch import nn

from torchrl_mega.selection import GoalDiscSelector

from .conftest import make_train_env


def separable(n):
    """Start observations and goals whose episodes succeed iff the goal lies right of the start."""
    s0 = torch.rand(n, 2)
    goal = torch.rand(n, 2) * 4 - 2
    return s0, goal, goal[:, 0] > s0[:, 0]


def test_architecture_is_the_critics(pointmaze_replay, agent):
    disc = GoalDiscSelector(pointmaze_replay, agent, obs_dim=2, goal_dim=2)
    widths = [m.out_features for m in disc.discriminator if isinstance(m, nn.Linear)]
    assert widths == [32, 32, 1]
    assert sum(isinstance(m, nn.LayerNorm) for m in disc.discriminator) == 2
    assert disc.cutoff is None


def test_learns_a_separable_target(pointmaze_replay, agent):
    disc = GoalDiscSelector(pointmaze_replay, agent, obs_dim=2, goal_dim=2)
    s0, goal, success = separable(200)
    disc.episode_end(success, s0, goal)
    s_test, g_test, y_test = separable(1000)
    before = ((disc.predict(s_test, g_test) > 0.5) == y_test).float().mean()
    for _ in range(400):
        disc.train_discriminator()
    accuracy = ((disc.predict(s_test, g_test) > 0.5) == y_test).float().mean()
    assert accuracy > 0.9 and accuracy > before + 0.2
    assert disc.last_loss < 0.3


def test_keeps_the_most_recent_episodes(pointmaze_replay, agent):
    disc = GoalDiscSelector(pointmaze_replay, agent, obs_dim=2, goal_dim=2, history=200)
    s0 = torch.arange(300.0).unsqueeze(-1).expand(300, 2)
    disc.episode_end(torch.zeros(300, dtype=torch.bool), s0, s0)
    assert disc.num_episodes == 200
    assert sorted(disc._start[:, 0].tolist()) == list(range(100, 300))
    with pytest.raises(ValueError, match="start observation"):
        disc.episode_end(torch.tensor([True]))


def test_training_cadence(pointmaze_replay, agent):
    disc = GoalDiscSelector(pointmaze_replay, agent, obs_dim=2, goal_dim=2)
    disc.episode_end(*reversed(separable(50)))  # success, goal, s0 order does not matter for cadence
    for step in range(1, 501):
        disc.optimization_step(step)
    assert int(disc.trainings) == 2  # at 250 and 500


def test_picks_the_most_intermediate_candidate(pointmaze_replay, agent):
    disc = GoalDiscSelector(pointmaze_replay, agent, obs_dim=2, goal_dim=2)
    s0, goal, success = separable(200)
    disc.episode_end(success, s0, goal)
    for _ in range(50):
        disc.train_discriminator()
    obs = torch.rand(3, 2)
    goals = disc.select(obs, torch.zeros(3, 2), obs)
    cand = disc.last.goals
    p = disc.predict(obs[:, None].expand(-1, 100, -1), cand)
    assert torch.equal(goals, cand[torch.arange(3), (p - 0.5).abs().argmin(1)])
    assert disc.metrics()["goal_disc_prediction"] == pytest.approx(
        float(p.gather(1, (p - 0.5).abs().argmin(1, keepdim=True)).mean()), abs=1e-6
    )


def test_state_dict_round_trip(pointmaze_replay, agent):
    disc = GoalDiscSelector(pointmaze_replay, agent, obs_dim=2, goal_dim=2)
    s0, goal, success = separable(150)
    disc.episode_end(success, s0, goal)
    for _ in range(5):
        disc.train_discriminator()
    fresh = GoalDiscSelector(pointmaze_replay, agent, obs_dim=2, goal_dim=2)
    fresh.load_state_dict(disc.state_dict())
    assert fresh.num_episodes == 150 and int(fresh.trainings) == 5
    assert torch.equal(fresh.predict(s0, goal), disc.predict(s0, goal))
    assert fresh.optimizer.state_dict()["state"][0]["step"] == 5  # Adam state came along
    for d in (disc, fresh):
        torch.manual_seed(3)
        d.train_discriminator()
    assert torch.equal(fresh.predict(s0, goal), disc.predict(s0, goal))


def test_learns_from_the_transform(pointmaze_replay, agent, reward_fn):
    disc = GoalDiscSelector(pointmaze_replay, agent, obs_dim=2, goal_dim=2)
    env = make_train_env(disc, reward_fn, (5, 5))
    env.set_seed(0)
    td = env.rollout(10, break_when_any_done=False)
    assert disc.num_episodes == 4
    starts = td["observation"][:, [0, 5]].transpose(0, 1).reshape(4, 2)  # episodes end together
    goals = td["desired_goal"][:, [0, 5]].transpose(0, 1).reshape(4, 2)
    assert torch.equal(disc._start[:4], starts) and torch.equal(disc._goal[:4], goals)
    success = td["next", "intrinsic_success"][:, [4, 9]].transpose(0, 1).reshape(4).float()
    assert torch.equal(disc._success[:4], success)
