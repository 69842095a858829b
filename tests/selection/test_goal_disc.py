"""GoalDisc: raw inputs, batches with replacement from the most recent, cadence, selection, state."""

from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from scipy import stats
from torch import nn

from torchrl_mega.selection import GoalDiscSelector, make_selector
from torchrl_mega.training import compose_config

from .conftest import make_train_env

CONF = Path(__file__).parents[2] / "conf"
SMALL = {"obs_dim": 2, "goal_dim": 2, "hidden": (32, 32), "layer_norm": True}


def small_disc(replay, agent=None, **kwargs):
    return GoalDiscSelector(replay, agent, **{**SMALL, **kwargs})


def separable(n):
    """Start observations and goals whose episodes succeed iff the goal lies right of the start."""
    s0 = torch.rand(n, 2)
    goal = torch.rand(n, 2) * 4 - 2
    return s0, goal, goal[:, 0] > s0[:, 0]


def numbered(first, n):
    """``n`` failed episodes numbered ``first ..``: start ``[id, 0]``, goal ``[0, id]``."""
    ids = torch.arange(first, first + n, dtype=torch.float32)
    zeros = torch.zeros(n)
    return torch.zeros(n, dtype=torch.bool), torch.stack([ids, zeros], -1), torch.stack([zeros, ids], -1)


def widths(disc):
    return [m.out_features for m in disc.discriminator if isinstance(m, nn.Linear)]


def test_architecture_comes_from_plain_arguments(pointmaze_replay, agent):
    # The agent's critic is 32 x 32: the selector no longer reads it; the default is the paper's critic.
    disc = GoalDiscSelector(pointmaze_replay, agent, obs_dim=2, goal_dim=2)
    assert widths(disc) == [512, 512, 512, 1]
    assert sum(isinstance(m, nn.LayerNorm) for m in disc.discriminator) == 3
    assert disc.cutoff is None
    disc = GoalDiscSelector(pointmaze_replay, obs_dim=2, goal_dim=2, hidden=(16, 8), layer_norm=False)
    assert widths(disc) == [16, 8, 1]
    assert not any(isinstance(m, nn.LayerNorm) for m in disc.discriminator)
    assert sum(isinstance(m, nn.GELU) for m in disc.discriminator) == 2


def test_the_factory_fills_the_architecture_from_the_agent_config(pointmaze_replay, agent):
    root = compose_config("selector=goaldisc", "agent.hidden=[24,24]", "agent.layer_norm=false")
    cfg = OmegaConf.to_container(root.selector, resolve=True)
    assert (cfg["hidden"], cfg["layer_norm"]) == ([24, 24], False)
    selector = make_selector(
        cfg, replay=pointmaze_replay, agent=agent, env_cfg={"max_episode_steps": 50}, obs_dim=2, goal_dim=2
    )
    assert isinstance(selector, GoalDiscSelector) and selector.cutoff is None
    assert widths(selector) == [24, 24, 1]
    assert not any(isinstance(m, nn.LayerNorm) for m in selector.discriminator)


def test_inputs_are_raw_not_normalised(pointmaze_replay, agent):
    agent.normalizer.update(torch.randn(1000, 4) * 5 + 3)  # a normaliser far from the identity
    disc = small_disc(pointmaze_replay, agent)
    s0, goal = torch.randn(7, 2) * 4, torch.randn(7, 2) * 4
    expected = disc.discriminator(torch.cat([s0, goal], -1)).squeeze(-1)
    assert torch.equal(disc.logits(s0, goal), expected)
    assert torch.equal(disc.predict(s0, goal), torch.sigmoid(expected))
    seen = []
    disc.discriminator.register_forward_hook(lambda module, args, out: seen.append(args[0].detach()))
    success, s0, goal = numbered(0, 150)
    disc.episode_end(success, s0, goal)
    disc.train_discriminator()
    rows = torch.cat([s0, goal], -1)
    assert bool((seen[-1][:, None] == rows[None]).all(-1).any(1).all())  # every input row is a raw episode


def test_batches_are_drawn_with_replacement_from_the_most_recent(pointmaze_replay):
    torch.manual_seed(0)
    disc = small_disc(pointmaze_replay, history=200, batch_size=100)
    disc.episode_end(*numbered(0, 300))
    batches = []
    disc.discriminator.register_forward_hook(lambda module, args, out: batches.append(args[0].detach()))
    for _ in range(40):
        disc.train_discriminator()
    assert len(batches) == 40 and all(b.shape == (100, 4) for b in batches)
    ids = torch.stack([b[:, 0] for b in batches]).long()
    assert torch.equal(ids.float(), torch.stack([b[:, 3] for b in batches]))  # start and goal of one episode
    assert int(ids.min()) >= 100 and int(ids.max()) < 300  # only the 200 most recent
    # With replacement: 100 draws from 200 repeat one (the chance of none is ~1e-11 per batch).
    assert all(int(row.unique().numel()) < 100 for row in ids)
    counts = torch.bincount(ids.flatten() - 100, minlength=200).numpy()
    assert stats.chisquare(counts).pvalue > 1e-3  # uniform over the ring


def test_training_waits_for_more_than_a_batch_of_episodes(pointmaze_replay):
    disc = small_disc(pointmaze_replay, batch_size=100)
    disc.episode_end(*numbered(0, 100))
    disc.optimization_step(250)
    assert int(disc.trainings) == 0  # 100 recorded: not more than a batch
    disc.episode_end(*numbered(100, 1))
    disc.optimization_step(251)
    assert int(disc.trainings) == 0  # off the cadence
    disc.optimization_step(500)
    assert int(disc.trainings) == 1


def test_training_cadence_fires_at_multiples_of_its_period(pointmaze_replay):
    disc = small_disc(pointmaze_replay)
    disc.episode_end(*numbered(0, 150))
    trained_at = []
    for step in range(1, 1001):  # the training loop's optimisation calls, from the first env step
        before = int(disc.trainings)
        disc.optimization_step(step)
        if int(disc.trainings) > before:
            trained_at.append(step)
    assert trained_at == [250, 500, 750, 1000]  # the reference's `call % 250 == 0`


def test_learns_a_separable_target(pointmaze_replay, agent):
    disc = small_disc(pointmaze_replay, agent)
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
    disc = small_disc(pointmaze_replay, agent, history=200)
    s0 = torch.arange(300.0).unsqueeze(-1).expand(300, 2)
    disc.episode_end(torch.zeros(300, dtype=torch.bool), s0, s0)
    assert disc.num_episodes == 200 and disc.num_recorded == 300
    assert sorted(disc._start[:, 0].tolist()) == list(range(100, 300))
    with pytest.raises(ValueError, match="start observation"):
        disc.episode_end(torch.tensor([True]))


def test_picks_the_most_intermediate_candidate(pointmaze_replay, agent):
    disc = small_disc(pointmaze_replay, agent)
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
    disc = small_disc(pointmaze_replay, agent)
    s0, goal, success = separable(150)
    disc.episode_end(success, s0, goal)
    for _ in range(5):
        disc.train_discriminator()
    fresh = small_disc(pointmaze_replay, agent)
    fresh.load_state_dict(disc.state_dict())
    assert fresh.num_episodes == 150 and fresh.num_recorded == 150 and int(fresh.trainings) == 5
    assert torch.equal(fresh.predict(s0, goal), disc.predict(s0, goal))
    assert fresh.optimizer.state_dict()["state"][0]["step"] == 5  # Adam state came along
    for d in (disc, fresh):
        torch.manual_seed(3)
        d.train_discriminator()
    assert torch.equal(fresh.predict(s0, goal), disc.predict(s0, goal))


def test_learns_from_the_transform(pointmaze_replay, agent, reward_fn):
    disc = small_disc(pointmaze_replay, agent)
    env = make_train_env(disc, reward_fn, (5, 5))
    env.set_seed(0)
    td = env.rollout(10, break_when_any_done=False)
    assert disc.num_episodes == 4
    starts = td["observation"][:, [0, 5]].transpose(0, 1).reshape(4, 2)  # episodes end together
    goals = td["desired_goal"][:, [0, 5]].transpose(0, 1).reshape(4, 2)
    assert torch.equal(disc._start[:4], starts) and torch.equal(disc._goal[:4], goals)
    # The target is whether the goal was reached at any step, the last one included (the transform hands it
    # over as ``achieved``; intrinsic success leaves the last step out). Random actions: either may happen.
    reached = td["next", "goal_reached"].reshape(2, 2, 5).any(-1).transpose(0, 1).reshape(4).float()
    assert torch.equal(disc._success[:4], reached)
