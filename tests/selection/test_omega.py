"""OMEGA: alpha from the KL of desired to achieved goals, its refit cadence, the env-goal / MEGA switch."""

import math

import pytest
import torch
from scipy import stats

from torchrl_mega.density import KDEDensity
from torchrl_mega.selection import OMEGASelector, QCutoff, ReplayDensity, omega_alpha
from torchrl_mega.selection.candidates import sample_stored

from .conftest import make_replay

C = torch.tensor([3.0, 2.0])  # the constant desired goal of the buffers below


@pytest.fixture(scope="module")
def constant_goal_replay(pointmaze_replay, reward_fn):
    """PointMaze's transitions, but every stored env goal is C: p_dg is then a single kernel."""
    data = pointmaze_replay[:].exclude("index")
    data["env_goal"] = C.expand(data.shape[0], 2).clone()
    data["next", "env_goal"] = data["env_goal"].clone()
    replay = make_replay(reward_fn)
    replay.extend(data.reshape(-1))
    return replay


def omega(replay, agent=None, cutoff=False, **kwargs):
    density = ReplayDensity(KDEDensity(), replay, fit_samples=2000)
    return OMEGASelector(
        replay, agent, density=density, cutoff=QCutoff(0.98, 50) if cutoff else None, **kwargs
    )


def test_alpha_formula():
    assert omega_alpha(0.0) == 1.0 and omega_alpha(4.0) == 1.0  # b + KL <= 1
    assert omega_alpha(5.0) == 0.5 and omega_alpha(13.0) == pytest.approx(0.1)
    assert omega_alpha(5.0, bias=-1.0) == 0.25


def test_kl_and_alpha_with_known_densities(constant_goal_replay):
    selector = omega(constant_goal_replay, kl_every=100)
    assert float(selector.alpha) == 0.0 and math.isnan(float(selector.kl))  # until the first fit
    selector.optimization_step(99)
    assert float(selector.alpha) == 0.0  # off the cadence: calls 100, 200, ...
    selector.optimization_step(100)
    # p_dg: 1,000 copies of C in the achieved-goal z-space, so log p_dg(C) = log N(0; 0, h^2 I) in 2-D
    log_p_dg = -math.log(2 * math.pi * 0.1**2)
    log_p_ag = float(selector.density.model.log_prob(C.unsqueeze(0)).double())
    expected_kl = log_p_dg - log_p_ag
    assert float(selector.kl) == pytest.approx(expected_kl, abs=1e-3)
    assert float(selector.alpha) == pytest.approx(omega_alpha(expected_kl), rel=1e-4)
    assert 0.0 < float(selector.alpha) < 1.0
    # p_dg was normalised with the achieved-goal statistics
    dg = selector.dg_density
    assert torch.equal(dg.mean, selector.density.model.mean) and torch.equal(
        dg.std, selector.density.model.std
    )


def test_desired_goals_like_the_achieved_ones_give_alpha_one(pointmaze_replay, reward_fn):
    data = pointmaze_replay[:].exclude("index")
    data["env_goal"] = data["next", "achieved_goal"].clone()  # p_dg = p_ag
    replay = make_replay(reward_fn)
    replay.extend(data.reshape(-1))
    selector = omega(replay, kl_every=1)
    selector.optimization_step(1)
    assert float(selector.kl) < 4.0 and float(selector.alpha) == 1.0


def test_far_desired_goals_give_small_alpha(pointmaze_replay):
    # the real PointMaze env goals (cell (9, 9)) are far from these random walks near the start
    selector = omega(pointmaze_replay, kl_every=1)
    selector.optimization_step(1)
    assert float(selector.kl) > 20 and float(selector.alpha) < 0.05


def starts(replay, n):
    data = replay[:]
    first = (data["episode_step"].squeeze(-1) == 0).nonzero().squeeze(-1)
    first = first[torch.arange(n) % first.numel()]
    return data["observation"][first], data["achieved_goal"][first]


def test_env_goal_kept_only_if_its_q_passes_the_cutoff(pointmaze_replay, agent):
    selector = omega(pointmaze_replay, agent, cutoff=True)
    selector.optimization_step(1)
    selector.alpha.fill_(1.0)
    obs, ag = starts(pointmaze_replay, 6)
    env_goal = sample_stored(pointmaze_replay, 6) + torch.randn(6, 2)  # distinct per env
    q_env = agent.q_value(obs, env_goal).squeeze(-1)
    middle = q_env.sort().values[2:4].mean()  # between two Q-values: no float tie with the batched call
    selector.cutoff.value.fill_(float(middle))
    goals = selector.select(obs, env_goal, ag)
    passes = q_env >= float(selector.cutoff.value)
    assert passes.any() and (~passes).any()
    assert torch.equal(goals[passes], env_goal[passes])
    # the others got MEGA's pick: a candidate
    ctx = selector.last
    mega = ctx.goals[torch.arange(6), ctx.index]
    assert torch.equal(goals[~passes], mega[~passes])
    assert selector.metrics()["env_goal_fraction"] == pytest.approx(float(passes.float().mean()))


def test_env_goal_frequency_is_alpha(pointmaze_replay):
    selector = omega(pointmaze_replay)  # no cutoff: kept with probability alpha
    selector.optimization_step(1)
    selector.alpha.fill_(0.5)
    n = 2000
    obs, ag = starts(pointmaze_replay, n)
    env_goal = torch.full((n, 2), 100.0)  # never a stored goal
    goals = selector.select(obs, env_goal, ag)
    kept = int((goals == 100.0).all(-1).sum())
    assert stats.binomtest(kept, n, 0.5).pvalue > 1e-3
    assert stats.binomtest(kept, n, 0.4).pvalue < 1e-6  # power


def test_state_dict_round_trip(constant_goal_replay):
    selector = omega(constant_goal_replay, kl_every=1)
    selector.optimization_step(1)
    fresh = omega(constant_goal_replay, kl_every=1)
    fresh.load_state_dict(selector.state_dict())
    assert float(fresh.alpha) == float(selector.alpha) > 0 and float(fresh.kl) == float(selector.kl)
    x = sample_stored(constant_goal_replay, 20)
    assert torch.equal(fresh.dg_density.log_prob(x), selector.dg_density.log_prob(x))
    m = fresh.metrics()
    assert m["omega_alpha"] == float(selector.alpha) and m["omega_kl"] == float(selector.kl)
