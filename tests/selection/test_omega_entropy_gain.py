"""OMEGAEntropyGainSelector (appendix D.3, Figure 11): OMEGA's alpha switch in front of entropy-gain picks."""

import math

import pytest
import torch
from scipy import stats

from tests.training.test_train import SHORT_EPISODES, run
from torchrl_mega.density import KDEDensity
from torchrl_mega.selection import (
    EntropyGainSelector,
    OMEGAEntropyGainSelector,
    OMEGASelector,
    QCutoff,
    ReplayDensity,
    make_selector,
    omega_alpha,
)
from torchrl_mega.selection.candidates import sample_stored
from torchrl_mega.training import compose_config

from .test_omega import (
    C,
    constant_goal_replay,  # noqa: F401  (the fixture: every stored env goal is C)
    starts,
)

GAIN = {"num_candidates": 20, "conditional_fit_every": 1, "conditional_samples": 1000}


def density(replay):
    return ReplayDensity(KDEDensity(), replay, fit_samples=2000)


def omega_gain(replay, agent=None, cutoff=False, **kwargs):
    cutoff = QCutoff(0.98, 50) if cutoff else None
    return OMEGAEntropyGainSelector(replay, agent, density=density(replay), cutoff=cutoff, **GAIN, **kwargs)


def seeded(seed, fn, *args):
    torch.manual_seed(seed)
    return fn(*args)


def test_update_alpha_is_omegas(constant_goal_replay):  # noqa: F811
    selector = omega_gain(constant_goal_replay, kl_every=100)
    assert float(selector.alpha) == 0.0 and math.isnan(float(selector.kl))  # until the first fit
    selector.optimization_step(99)
    assert float(selector.alpha) == 0.0 and selector.conditional_fitted  # its own cadence: every call
    seeded(0, selector.optimization_step, 100)
    # every stored env goal is C: p_dg is one kernel in the achieved-goal z-space, log p_dg(C) = -log 2 pi h^2
    log_p_ag = float(selector.density.model.log_prob(C.unsqueeze(0)).double())
    expected_kl = -math.log(2 * math.pi * 0.1**2) - log_p_ag
    assert float(selector.kl) == pytest.approx(expected_kl, abs=1e-3)
    assert float(selector.alpha) == pytest.approx(omega_alpha(expected_kl), rel=1e-4)
    assert 0.0 < float(selector.alpha) < 1.0
    # the same alpha as OMEGA's on the same replay, with the same achieved-goal fit
    omega = OMEGASelector(constant_goal_replay, density=density(constant_goal_replay), kl_every=100)
    seeded(0, omega.optimization_step, 100)
    assert float(selector.kl) == float(omega.kl) and float(selector.alpha) == float(omega.alpha)
    m = selector.metrics()
    assert (m["omega_alpha"], m["omega_kl"]) == (float(selector.alpha), float(selector.kl))


def test_without_the_env_goal_it_picks_what_entropy_gain_picks(pointmaze_replay, agent):
    selector = omega_gain(pointmaze_replay, agent, cutoff=True)
    gain = EntropyGainSelector(
        pointmaze_replay, agent, density=density(pointmaze_replay), cutoff=QCutoff(0.98, 50), **GAIN
    )
    for s in (selector, gain):
        seeded(0, s.optimization_step, 1)
    selector.alpha.fill_(0.0)
    obs, ag = starts(pointmaze_replay, 6)
    env_goal = torch.full((6, 2), 100.0)
    goals = seeded(1, selector.select, obs, env_goal, ag)
    expected = seeded(1, gain.select, obs, env_goal, ag)
    assert torch.equal(goals, expected) and not (goals == 100.0).all(-1).any()
    mine, theirs = selector.last, gain.last
    assert torch.equal(mine.index, theirs.index) and torch.equal(mine.extra["score"], theirs.extra["score"])
    assert not mine.extra["env_goal"].any()
    m = selector.metrics()
    assert m["env_goal_fraction"] == 0.0 and m["entropy_gain_score"] == gain.metrics()["entropy_gain_score"]


def test_the_env_goal_is_kept_with_probability_alpha(pointmaze_replay):
    selector = omega_gain(pointmaze_replay)  # no cutoff: kept with probability alpha
    gain = EntropyGainSelector(pointmaze_replay, density=density(pointmaze_replay), **GAIN)
    for s in (selector, gain):
        seeded(0, s.optimization_step, 1)
    selector.alpha.fill_(0.5)
    n = 400
    obs, ag = starts(pointmaze_replay, n)
    env_goal = torch.full((n, 2), 100.0)  # never a stored goal
    goals = seeded(2, selector.select, obs, env_goal, ag)
    kept = (goals == 100.0).all(-1)
    assert torch.equal(kept, selector.last.extra["env_goal"])
    assert stats.binomtest(int(kept.sum()), n, 0.5).pvalue > 1e-3
    assert stats.binomtest(int(kept.sum()), n, 0.35).pvalue < 1e-6  # power
    # the others are the entropy-gain pick from the same candidates
    expected = seeded(2, gain.select, obs, env_goal, ag)
    assert torch.equal(goals[~kept], expected[~kept])
    assert selector.metrics()["env_goal_fraction"] == pytest.approx(float(kept.float().mean()))


def test_the_env_goal_is_kept_only_if_its_q_passes_the_cutoff(pointmaze_replay, agent):
    selector = omega_gain(pointmaze_replay, agent, cutoff=True)
    selector.optimization_step(1)
    selector.alpha.fill_(1.0)
    obs, ag = starts(pointmaze_replay, 6)
    env_goal = sample_stored(pointmaze_replay, 6) + torch.randn(6, 2)
    q_env = agent.q_value(obs, env_goal).squeeze(-1)
    selector.cutoff.value.fill_(float(q_env.sort().values[2:4].mean()))
    goals = selector.select(obs, env_goal, ag)
    passes = q_env >= float(selector.cutoff.value)
    assert passes.any() and (~passes).any()
    assert torch.equal(goals[passes], env_goal[passes])
    ctx = selector.last
    assert torch.equal(goals[~passes], ctx.goals[torch.arange(6), ctx.index][~passes])


def test_state_dict_round_trip(constant_goal_replay):  # noqa: F811
    selector = omega_gain(constant_goal_replay, kl_every=1)
    selector.optimization_step(1)
    fresh = omega_gain(constant_goal_replay, kl_every=1)
    fresh.load_state_dict(selector.state_dict())
    assert float(fresh.alpha) == float(selector.alpha) > 0 and float(fresh.kl) == float(selector.kl)
    assert fresh.conditional_fitted
    x = sample_stored(constant_goal_replay, 20)
    for name in ("dg_density", "behavioural_density", "density"):
        assert torch.equal(getattr(fresh, name).log_prob(x), getattr(selector, name).log_prob(x)), name
    pairs = torch.cat([x, x.flip(0)], -1)
    assert torch.equal(fresh.joint_density.log_prob(pairs), selector.joint_density.log_prob(pairs))


def test_the_two_kinds_of_kde_have_their_own_settings(pointmaze_replay):
    selector = OMEGAEntropyGainSelector(
        pointmaze_replay,
        density=ReplayDensity(KDEDensity(bandwidth=0.2), pointmaze_replay),
        conditional_bandwidth=0.3,
        dg_kernel="exponential",
    )
    assert (selector.behavioural_density.bandwidth, selector.joint_density.bandwidth) == (0.3, 0.3)
    assert (selector.dg_density.kernel, selector.dg_density.bandwidth) == (
        "exponential",
        0.2,
    )  # p_ag's bandwidth
    assert selector.behavioural_density.kernel == "gaussian"
    with pytest.raises(TypeError, match=r"kernel= is ambiguous: pass conditional_kernel= .* or dg_kernel="):
        OMEGAEntropyGainSelector(pointmaze_replay, density=density(pointmaze_replay), kernel="exponential")


def test_the_factory_builds_it_from_the_config(pointmaze_replay, agent):
    cfg = compose_config("env=pointmaze", "selector=omega_entropy_gain", "selector.bias=-2.0")
    selector = make_selector(
        cfg.selector,
        replay=pointmaze_replay,
        agent=agent,
        density_cfg=cfg.density,
        env_cfg=cfg.env,
        obs_dim=2,
        goal_dim=2,
    )
    assert type(selector) is OMEGAEntropyGainSelector and selector.cutoff is not None
    assert (selector.bias, selector.kl_every, selector.kl_samples) == (-2.0, 100, 1000)
    # the conditional's cadence defaults to the episode length; its KDEs and p_dg take the density's kernel
    assert selector.conditional_fit_every == cfg.env.max_episode_steps == 50
    assert selector.behavioural_density.bandwidth == selector.dg_density.bandwidth == cfg.density.bandwidth
    cfg = {"name": "omega_entropy_gain", "conditional_fit_every": 7, "bandwidth": 0.3, "cutoff": False}
    selector = make_selector(cfg, replay=pointmaze_replay, agent=None, obs_dim=2, goal_dim=2)
    assert selector.conditional_fit_every == 7 and selector.cutoff is None
    assert selector.joint_density.bandwidth == 0.3 and selector.dg_density.bandwidth == 0.1


def test_train_py_runs_it(tmp_path):
    args = [
        "env=pointmaze",
        "selector=omega_entropy_gain",
        *SHORT_EPISODES,
        "train.total_steps=400",
        "train.relabel_warmup_steps=200",
        "selector.kl_every=20",
        "selector.conditional_samples=1000",
        f"hydra.run.dir={tmp_path}/run",
    ]
    proc = run(args, tmp_path)
    assert "done: pointmaze / omega_entropy_gain / ddpg, 400 env steps" in proc.stdout
    scalars = tmp_path / "run" / "logs" / "scalars"
    for name in ("intrinsic_success", "omega_alpha", "omega_kl", "entropy_gain_score", "env_goal_fraction"):
        assert (scalars / f"{name}.csv").exists(), name
    state = torch.load(tmp_path / "run" / "checkpoint" / "state.pt", weights_only=False)
    saved = state["selector"]  # OMEGA's state beside the entropy gain's conditional KDEs
    assert {
        "alpha",
        "kl",
        "dg_density.samples",
        "behavioural_density.samples",
        "joint_density.samples",
    } <= set(saved)
    assert math.isfinite(float(saved["kl"]))
