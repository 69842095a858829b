"""MEGA, Diverse, Achieved, MinQ and the density/refit pairing, on a real PointMaze replay buffer."""

import numpy as np
import pytest
import torch
from scipy import stats
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_mega.density import FlowDensity, KDEDensity, RNDDensity
from torchrl_mega.selection import (
    AchievedSelector,
    Candidates,
    DiverseSelector,
    MEGASelector,
    MinQSelector,
    QCutoff,
    ReplayDensity,
)
from torchrl_mega.selection.candidates import sample_stored, stored


def starts(replay, n=4):
    """First observations, env goals and first achieved goals of ``n`` stored episodes."""
    data = replay[:]
    first = (data["episode_step"].squeeze(-1) == 0).nonzero().squeeze(-1)[:n]
    return data["observation"][first], data["env_goal"][first], data["achieved_goal"][first]


def median_q(agent, replay, obs):
    goals = stored(replay)
    q = agent.q_value(obs[:, None].expand(-1, goals.shape[0], -1), goals[None].expand(obs.shape[0], -1, -1))
    return float(q.median())


def mega(replay, agent, cutoff=True, **kwargs):
    density = ReplayDensity(KDEDensity(), replay, **kwargs)
    return MEGASelector(replay, agent, density=density, cutoff=QCutoff(0.98, 50) if cutoff else None)


def test_mega_picks_the_lowest_density_valid_candidate(pointmaze_replay, agent):
    selector = mega(pointmaze_replay, agent)
    selector.optimization_step(1)
    obs, env_goal, ag = starts(pointmaze_replay)
    selector.cutoff.value.fill_(median_q(agent, pointmaze_replay, obs))
    goals = selector.select(obs, env_goal, ag)
    ctx = selector.last
    n, num = ctx.goals.shape[:2]
    assert goals.shape == (4, 2) and num == 100
    # independent recomputation: Q of every candidate, validity, density
    q = agent.q_value(obs[:, None].expand(n, num, 2), ctx.goals).squeeze(-1)
    assert torch.allclose(q, ctx.q, atol=1e-5)
    valid = q >= float(selector.cutoff.value)
    assert bool((valid.any(1) & ~valid.all(1)).any()), "the test needs rows with valid and invalid candidates"
    log_p = selector.density.model.log_prob(ctx.goals)
    for i in range(n):
        if valid[i].any():
            best = log_p[i].masked_fill(~valid[i], float("inf")).argmin()
            assert torch.equal(goals[i], ctx.goals[i, best])
            assert bool((log_p[i][valid[i]] >= log_p[i, best]).all())
        else:
            assert torch.equal(goals[i], ctx.goals[i, q[i].argmax()])


def test_all_invalid_takes_the_highest_q(pointmaze_replay, agent):
    selector = mega(pointmaze_replay, agent)
    selector.optimization_step(1)
    selector.cutoff.value.fill_(1e6)  # nothing passes
    obs, env_goal, ag = starts(pointmaze_replay)
    goals = selector.select(obs, env_goal, ag)
    ctx = selector.last
    q = agent.q_value(obs[:, None].expand(-1, 100, -1), ctx.goals).squeeze(-1)
    assert torch.equal(goals, ctx.goals[torch.arange(4), q.argmax(1)])
    assert selector.metrics()["all_invalid_fraction"] == 1.0


def test_empty_buffer_pursues_the_env_goal(reward_fn, agent):
    empty = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    selector = mega(empty, agent)
    selector.optimization_step(1)  # nothing to fit: no error
    g = torch.randn(3, 2)
    assert torch.equal(selector.select(torch.zeros(3, 2), g, torch.zeros(3, 2)), g)
    assert not selector.density.fitted


def test_unfitted_density_picks_among_valid_candidates(pointmaze_replay, agent):
    selector = mega(pointmaze_replay, agent)
    obs, env_goal, ag = starts(pointmaze_replay)
    selector.cutoff.value.fill_(median_q(agent, pointmaze_replay, obs))
    selector.select(obs, env_goal, ag)
    ctx = selector.last
    chosen_valid = ctx.valid[torch.arange(4), ctx.index]
    assert bool(chosen_valid[ctx.valid.any(1)].all())


def fixed_context(goals, valid, n_rows):
    """The same candidates (and validity) for ``n_rows`` envs, to test a selector's choice statistically."""
    n = n_rows
    return Candidates(
        observation=torch.zeros(n, 2),
        desired_goal=torch.zeros(n, 2),
        achieved_goal=torch.zeros(n, 2),
        goals=goals.expand(n, -1, -1),
        q=None,
        valid=valid.expand(n, -1),
    )


def test_diverse_frequencies_follow_inverse_density(pointmaze_replay):
    selector = DiverseSelector(pointmaze_replay, density=ReplayDensity(KDEDensity(), pointmaze_replay))
    selector.optimization_step(1)
    goals = sample_stored(pointmaze_replay, 6).unsqueeze(0)  # 6 candidates
    valid = torch.tensor([[True, True, True, True, True, False]])
    rows = 20_000
    index = selector._choose(fixed_context(goals, valid, rows))
    counts = np.bincount(index.numpy(), minlength=6)
    assert counts[5] == 0  # the invalid candidate is never drawn
    inv_p = torch.exp(-selector.density.model.log_prob(goals[0]).double())[:5].numpy()
    expected = inv_p / inv_p.sum() * rows
    assert stats.chisquare(counts[:5], expected).pvalue > 1e-3
    # power: the same counts reject uniform sampling over the valid candidates (Achieved's rule) ...
    assert expected.max() / expected.min() > 1.5, "candidates of too similar density for a power check"
    assert stats.chisquare(counts[:5], np.full(5, rows / 5)).pvalue < 1e-6
    # ... and proportional-to-density sampling
    p = 1 / inv_p
    assert stats.chisquare(counts[:5], p / p.sum() * rows).pvalue < 1e-6


def test_achieved_is_uniform_over_valid_candidates(pointmaze_replay):
    selector = AchievedSelector(pointmaze_replay)
    goals = sample_stored(pointmaze_replay, 5).unsqueeze(0)
    valid = torch.tensor([[True, False, True, True, True]])
    index = selector._choose(fixed_context(goals, valid, 8000))
    counts = np.bincount(index.numpy(), minlength=5)
    assert counts[1] == 0
    assert stats.chisquare(counts[[0, 2, 3, 4]]).pvalue > 1e-3


def test_minq_picks_the_lowest_valid_q(pointmaze_replay, agent):
    selector = MinQSelector(pointmaze_replay, agent, cutoff=QCutoff(0.98, 50))
    obs, env_goal, ag = starts(pointmaze_replay)
    selector.cutoff.value.fill_(median_q(agent, pointmaze_replay, obs))
    goals = selector.select(obs, env_goal, ag)
    ctx = selector.last
    q = agent.q_value(obs[:, None].expand(-1, 100, -1), ctx.goals).squeeze(-1)
    valid = q >= float(selector.cutoff.value)
    expected = q.masked_fill(~valid, float("inf")).argmin(1)
    assert torch.equal(goals, ctx.goals[torch.arange(4), expected])
    # without a cutoff MinQ still needs Q: the global minimum
    free = MinQSelector(pointmaze_replay, agent)
    goals = free.select(obs, env_goal, ag)
    q = agent.q_value(obs[:, None].expand(-1, 100, -1), free.last.goals).squeeze(-1)
    assert torch.equal(goals, free.last.goals[torch.arange(4), q.argmin(1)])
    with pytest.raises(ValueError, match="agent"):
        MinQSelector(pointmaze_replay, None)


def test_density_refit_cadence_and_entropy(pointmaze_replay):
    density = ReplayDensity(KDEDensity(), pointmaze_replay, fit_every=2, fit_samples=500, entropy_every=2)
    fitted_at = []
    for step in range(1, 8):
        before = density.model.samples.clone()
        density.maybe_fit(step)
        if not torch.equal(before, density.model.samples):
            fitted_at.append(step)
    assert fitted_at == [2, 4, 6] and int(density.fits) == 3
    assert density.model.samples.shape == (500, 2)
    # entropy estimated at the 2nd fit: -mean log p of 500 fresh samples, close to the stored goals' value
    reference = float(density.model.entropy(stored(pointmaze_replay)))
    assert abs(density.metrics()["ag_entropy"] - reference) < 0.5


def test_metrics(pointmaze_replay, agent):
    selector = mega(pointmaze_replay, agent)
    selector.optimization_step(1)
    obs, env_goal, ag = starts(pointmaze_replay)
    selector.select(obs, env_goal, ag)
    m = selector.metrics()
    assert m["cutoff"] == -3.0 and "cutoff_floor" in m and m["density_fits"] == 1.0
    chosen = selector.density.model.log_prob(selector.last.chosen).mean()
    assert m["goal_log_density"] == pytest.approx(float(chosen), abs=1e-5)
    assert 0.0 <= m["candidate_valid_fraction"] <= 1.0 and "goal_q" in m
    assert "goal_log_density" not in selector.metrics()  # means are per log interval


@pytest.mark.parametrize(
    "make_model",
    [
        lambda: KDEDensity(),
        lambda: FlowDensity(2, hidden_features=(16, 16)),
        lambda: RNDDensity(2, (16, 16), 8),
    ],
    ids=["kde", "flow", "rnd"],
)
def test_state_dict_round_trip(pointmaze_replay, agent, make_model):
    selector = MEGASelector(
        pointmaze_replay, agent, density=ReplayDensity(make_model(), pointmaze_replay, fit_samples=256)
    )
    for step in range(1, 4):
        selector.optimization_step(step)
    fresh = MEGASelector(
        pointmaze_replay, agent, density=ReplayDensity(make_model(), pointmaze_replay, fit_samples=256)
    )
    fresh.load_state_dict(selector.state_dict())
    x = sample_stored(pointmaze_replay, 50)
    assert torch.equal(fresh.density.log_prob(x), selector.density.log_prob(x))
    assert int(fresh.density.fits) == 3
    # training resumes identically (the online models' optimiser state came along)
    for s in (selector, fresh):
        torch.manual_seed(1)
        s.optimization_step(4)
    assert torch.allclose(fresh.density.log_prob(x), selector.density.log_prob(x))
    # the agent is referenced, not saved with the selector
    assert not any(k.startswith("agent") for k in selector.state_dict())
