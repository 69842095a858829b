"""make_selector / make_density / make_go_explore from the shipped conf/selector and conf/density files."""

import dataclasses
import inspect
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf

from torchrl_mega import config
from torchrl_mega.density import FlowDensity, KDEDensity, RNDDensity
from torchrl_mega.selection import (
    SELECTORS,
    EnvGoalSelector,
    GoalDiscSelector,
    GoalSelector,
    GoExploreTransform,
    factory,
    make_density,
    make_go_explore,
    make_selector,
)
from torchrl_mega.training import compose_config

CONF = Path(__file__).parents[2] / "conf"
SELECTOR_FILES = [
    "mega",
    "omega",
    "diverse",
    "achieved",
    "minq",
    "goaldisc",
    "entropy_gain",
    "omega_entropy_gain",
]
DENSITY_FILES = ["kde", "flow", "rnd", "rnd_reference"]
ENV_CFG = {"max_episode_steps": 50, "go_explore": 0.1}


def load(group, name, *overrides):
    """The group's node of the config ``python train.py <group>=<name>`` gets, as a plain mapping."""
    cfg = compose_config(f"{group}={name}", *overrides)
    return OmegaConf.to_container(cfg[group], resolve=True)


def build(replay, agent, selector_cfg, density_cfg):
    return make_selector(
        selector_cfg,
        replay=replay,
        agent=agent,
        density_cfg=density_cfg,
        env_cfg=ENV_CFG,
        obs_dim=2,
        goal_dim=2,
    )


def starts(replay, n=2):
    data = replay[:]
    first = (data["episode_step"].squeeze(-1) == 0).nonzero().squeeze(-1)[:n]
    return data["observation"][first], data["env_goal"][first], data["achieved_goal"][first]


def test_registry_matches_the_files():
    assert set(SELECTOR_FILES) | {"env"} == set(SELECTORS)
    assert {p.stem for p in (CONF / "selector").glob("*.yaml")} == set(SELECTORS)
    assert {p.stem for p in (CONF / "density").glob("*.yaml")} == set(DENSITY_FILES)


@pytest.mark.parametrize("name", SELECTOR_FILES)
def test_every_selector_builds_and_selects(pointmaze_replay, agent, name):
    cfg = load("selector", name)
    density_cfg = {**load("density", "kde"), "fit_samples": 1000}  # keep the test fast
    if name in ("entropy_gain", "omega_entropy_gain"):
        cfg["conditional_samples"] = 1000
    selector = build(pointmaze_replay, agent, cfg, density_cfg)
    assert isinstance(selector, GoalSelector)
    assert (selector.cutoff is not None) == cfg["cutoff"]
    obs, env_goal, ag = starts(pointmaze_replay)
    for step in range(1, 3):
        selector.optimization_step(step)
    goals = selector.select(obs, env_goal, ag)
    assert goals.shape == (2, 2) and torch.isfinite(goals).all()
    selector.episode_end(torch.tensor([True, False]), obs, goals)
    assert isinstance(selector.metrics(), dict)


@pytest.mark.parametrize("schemas", [config.SELECTOR_SCHEMAS, config.DENSITY_SCHEMAS])
def test_every_schema_setting_is_read_by_the_factory(schemas):
    """A setting the factory never reads would be a knob that does nothing."""
    source = inspect.getsource(factory)
    consumed = {"go_explore": "make_go_explore", "name": "structured("}
    for schema in set(schemas.values()):
        for f in dataclasses.fields(schema):
            assert f"cfg.{f.name}" in source or consumed.get(f.name, "\0") in source, (schema, f.name)


def test_the_files_only_name_their_schema():
    """One set of defaults: the shipped selector and density files set no value their schema has already."""
    for group, schemas in (("selector", config.SELECTOR_SCHEMAS), ("density", config.DENSITY_SCHEMAS)):
        for name, schema in schemas.items():
            values = OmegaConf.to_container(OmegaConf.load(CONF / group / f"{name}.yaml"))
            assert values.pop("defaults") == [f"schema_{name}", "_self_"]
            defaults = OmegaConf.to_container(OmegaConf.structured(schema))
            same = {k for k, v in values.items() if k != "name" and defaults.get(k) == v}
            assert not same, (group, name, same)


def test_partial_mappings_get_the_schema_defaults_and_unknown_keys_fail(pointmaze_replay, agent):
    selector = build(pointmaze_replay, agent, {"name": "omega"}, {"name": "flow"})
    assert selector.num_candidates == 100 and selector.bias == -3.0
    assert (selector.density.fit_every, selector.density.fit_samples) == (2, 1000)
    with pytest.raises(ValueError, match=r"selector\.num_candidate: not a setting of selector=mega \(did"):
        build(pointmaze_replay, agent, {"name": "mega", "num_candidate": 5}, None)
    with pytest.raises(ValueError, match=r"density=kde: .*could not be converted"):
        make_density({"name": "kde", "bandwidth": "wide"}, 2)


@pytest.mark.parametrize(("name", "cls"), [("kde", KDEDensity), ("flow", FlowDensity), ("rnd", RNDDensity)])
def test_densities_and_their_cadence(pointmaze_replay, agent, name, cls):
    density_cfg = load("density", name)
    model = make_density(density_cfg, goal_dim=2)
    assert isinstance(model, cls)
    selector = build(pointmaze_replay, agent, {"name": "mega", "cutoff": True}, density_cfg)
    cadence = {"kde": (1, 10_000), "flow": (2, 1_000), "rnd": (1, 256)}[name]
    assert (selector.density.fit_every, selector.density.fit_samples) == cadence
    assert (selector.density.entropy_every, selector.density.entropy_samples) == (250, 500)


def test_cutoff_parameters_and_gamma_come_from_the_config(pointmaze_replay, agent):
    cfg = {"name": "minq", "cutoff": True, "cutoff_start": -2.0, "cutoff_window": 5}
    selector = build(pointmaze_replay, agent, cfg, None)
    assert float(selector.cutoff.value) == -2.0 and selector.cutoff.window == 5
    assert selector.cutoff.absolute_floor == pytest.approx(-(1 - 0.98**40) / 0.02)  # agent gamma, T = 50


def test_goaldisc_uses_the_critics_architecture(pointmaze_replay, agent):
    cfg = load("selector", "goaldisc", "agent.hidden=[32,32]")  # ${agent.hidden}: the critic's widths
    selector = build(pointmaze_replay, agent, cfg, None)
    assert isinstance(selector, GoalDiscSelector) and selector.cutoff is None
    assert [m.out_features for m in selector.discriminator if isinstance(m, torch.nn.Linear)] == [32, 32, 1]


def test_go_explore_switch():
    assert make_go_explore({"go_explore": False}, ENV_CFG) is None
    t = make_go_explore({"go_explore": True}, {"go_explore": 0.01})
    assert isinstance(t, GoExploreTransform) and t.step == 0.01


def test_env_selector_and_errors(pointmaze_replay, agent):
    assert isinstance(build(pointmaze_replay, agent, {"name": "env"}, None), EnvGoalSelector)
    with pytest.raises(ValueError, match="cutoff"):
        build(pointmaze_replay, agent, {"name": "env", "cutoff": True}, None)
    with pytest.raises(ValueError, match="unknown selector"):
        build(pointmaze_replay, agent, {"name": "nope"}, None)
    with pytest.raises(ValueError, match="unknown density"):
        make_density({"name": "vae"}, 2)
    with pytest.raises(ValueError, match="agent"):
        build(pointmaze_replay, None, {"name": "mega", "cutoff": True}, None)
