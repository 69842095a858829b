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

from .conftest import make_agent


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
    # the reference's `call % k == 0`: calls 2, 4, 6
    assert fitted_at == [2, 4, 6] and int(density.fits) == 3
    assert density.model.samples.shape == (500, 2)
    # entropy estimated at calls 2, 4, 6 in goal units, from the KDE's own samples: close to the value on the
    # stored goals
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


def near_start_replay(num: int = 200) -> TensorDictReplayBuffer:
    """A buffer whose achieved goals all lie near PointMaze's start."""
    from tensordict import TensorDict

    rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1000))
    g = torch.Generator().manual_seed(1)
    rb.extend(TensorDict({("next", "achieved_goal"): 0.1 * torch.rand(num, 2, generator=g)}, [num]))
    return rb


def test_mega_picks_from_the_just_ended_episode():
    # stored goals near the start; the episode that just ended in each env went far (around (5, 5)) and is
    # not yet stored: it competes as a candidate and, being the lowest density, is picked
    rb = near_start_replay()
    selector = MEGASelector(rb, density=ReplayDensity(KDEDensity(), rb, fit_samples=1000))
    selector.optimization_step(1)
    recent = 5.0 + 0.1 * torch.rand(4, 50, 2)
    start = torch.zeros(4, 2)
    goals = selector.select(start, start, start, recent=recent, recent_lengths=torch.full((4,), 50))
    assert bool((goals > 4.9).all()), goals
    for i in range(4):  # each env picked from its own episode
        assert bool((recent[i] == goals[i]).all(-1).any())
    # without the ended episode it could only pick a stored goal
    assert bool((selector.select(start, start, start) < 0.2).all())


def test_density_is_fitted_once_before_the_first_selection():
    rb = near_start_replay()
    density = ReplayDensity(KDEDensity(), rb, fit_samples=1000)
    selector = MEGASelector(rb, density=density)
    assert not density.fitted
    start = torch.zeros(2, 2)
    selector.select(start, start, start)  # no optimisation step yet
    assert density.fitted and int(density.fits) == 1
    # MEGA's argmin is taken (not a uniform pick): the chosen goal is the candidate of lowest density
    ctx = selector.last
    log_p = density.log_prob(ctx.goals)
    assert torch.equal(ctx.index, log_p.argmin(1))
    # with an empty buffer, the forced fit uses the just-ended episodes' goals
    empty = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
    density = ReplayDensity(KDEDensity(), empty, fit_samples=500)
    selector = MEGASelector(empty, density=density)
    recent = torch.rand(2, 30, 2)
    goals = selector.select(start, start, start, recent=recent, recent_lengths=torch.tensor([30, 10]))
    assert density.fitted and density.model.samples.shape == (500, 2)
    assert bool((recent[0] == goals[0]).all(-1).any()) and bool((recent[1, :10] == goals[1]).all(-1).any())


@pytest.mark.parametrize("cls", [DiverseSelector, AchievedSelector])
def test_sampling_selectors_draw_by_abs_q_when_all_candidates_are_invalid(cls, pointmaze_replay):
    torch.manual_seed(0)
    agent = make_agent()
    kwargs = {"density": ReplayDensity(KDEDensity(), pointmaze_replay)} if cls is DiverseSelector else {}
    selector = cls(pointmaze_replay, agent, cutoff=QCutoff(0.98, 50), **kwargs)
    selector.optimization_step(1)
    selector.cutoff.value.fill_(10.0)  # nothing passes
    obs, env_goal, ag = starts(pointmaze_replay, 1)
    picks, expected, lowest = [], [], []
    for _ in range(400):
        selector.select(obs, env_goal, ag)
        q = selector.last.q[0].abs().double()
        picks.append(q[selector.last.index[0]])
        expected.append((q * q).sum() / q.sum())  # E|Q| of a draw in proportion to |Q|
        lowest.append(q.min())  # what "highest Q" (the argmin selectors' rule) would give
    picks, expected = torch.stack(picks), torch.stack(expected)
    assert float((picks.mean() - expected.mean()).abs()) < 4 * float(picks.std()) / 400**0.5
    assert float(picks.mean()) > float(torch.stack(lowest).mean()) + 8 * float(picks.std()) / 400**0.5


def test_selectors_take_a_q_function_not_an_agent(pointmaze_replay):
    # Q(s, g) = -|g - s|: MinQ picks the candidate farthest from the start; no agent object involved
    def q_function(observation, goal):
        return -(goal - observation).norm(dim=-1, keepdim=True)

    selector = MinQSelector(pointmaze_replay, q_function, cutoff=QCutoff(0.98, 50))
    selector.cutoff.value.fill_(-1e9)  # everything valid
    obs, env_goal, ag = starts(pointmaze_replay, 2)
    goals = selector.select(obs, env_goal, ag)
    distance = (selector.last.goals - obs[:, None]).norm(dim=-1)
    assert torch.equal(goals, selector.last.goals[torch.arange(2), distance.argmax(1)])
    with pytest.raises(ValueError, match="q_function"):
        MinQSelector(pointmaze_replay)
    with pytest.raises(TypeError, match="once"):
        MinQSelector(pointmaze_replay, q_function, agent=q_function)


@pytest.mark.parametrize("model", ["flow", "rnd"])
def test_first_fit_of_a_trained_density_works_under_no_grad(model):
    # collectors step envs (and so select goals) under no_grad; the forced first fit of a flow or RND trains
    rb = near_start_replay()
    small = {"hidden_features": (16, 16) if model == "flow" else (16,)}
    net = FlowDensity(2, **small) if model == "flow" else RNDDensity(2, **small)
    selector = MEGASelector(rb, density=ReplayDensity(net, rb, fit_samples=64))
    start = torch.zeros(2, 2)
    with torch.no_grad():
        goals = selector.select(start, start, start)
    assert selector.density.fitted and goals.shape == (2, 2)
