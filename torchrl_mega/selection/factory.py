"""Building selectors, density models and go-explore from (Hydra) config mappings.

Config keys (``conf/selector/*.yaml``, ``conf/density/*.yaml``; every key has the default shown here, so a
partial mapping works):

selector (all): ``name`` (mega, omega, diverse, achieved, minq, goaldisc, entropy_gain, env),
``cutoff`` (bool), ``go_explore`` (bool), ``num_candidates`` (100), ``cutoff_start`` (-3),
``cutoff_window`` (10), ``cutoff_lower_at`` (0.7), ``cutoff_raise_at`` (0.3), ``cutoff_step`` (1).
omega: ``bias`` (-3), ``kl_every`` (100), ``kl_samples`` (1000).
goaldisc: ``train_every`` (250), ``batch_size`` (100), ``history`` (200), ``train_steps`` (1), ``lr`` (1e-3),
``hidden`` and ``layer_norm`` (the critic's: ``conf/selector/goaldisc.yaml`` interpolates ``agent.hidden`` and
``agent.layer_norm``; null: 3 x 512 with LayerNorm, the paper's critic).
entropy_gain: ``num_achieved`` (10), ``conditional_fit_every`` (null: the episode length T),
``conditional_samples`` (10000), ``kernel`` (null: the density's, else gaussian), ``bandwidth`` (null: the
density's, else 0.1).

density: ``name`` (kde, flow, rnd), ``fit_every``, ``fit_samples``, ``entropy_every`` (250),
``entropy_samples`` (500); kde: ``kernel`` (gaussian), ``bandwidth`` (0.1); flow: ``num_transforms``
(6), ``hidden_features`` ([256, 256]), ``lr`` (1e-3); rnd: ``hidden_features`` ([256, 256]),
``out_features`` (128), ``lr`` (0.1), ``weight_decay`` (1e-5). Cadence defaults: kde every step on 10,000
samples, flow every 2 steps on 1,000, rnd every step on 256.

env (read): ``max_episode_steps`` (T), ``go_explore`` (the epsilon step, 0.1; 0.01 in Antmaze).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import torch
from torch import nn
from torchrl.data import ReplayBuffer

from torchrl_mega.density import DensityModel, FlowDensity, KDEDensity, RNDDensity
from torchrl_mega.selection.base import EnvGoalSelector, GoalSelector
from torchrl_mega.selection.cutoff import QCutoff
from torchrl_mega.selection.entropy_gain import EntropyGainSelector
from torchrl_mega.selection.go_explore import GoExploreTransform
from torchrl_mega.selection.goal_disc import GoalDiscSelector
from torchrl_mega.selection.omega import OMEGASelector
from torchrl_mega.selection.selectors import (
    AchievedSelector,
    DiverseSelector,
    MEGASelector,
    MinQSelector,
    ReplayDensity,
    module_device,
)

__all__ = [
    "DENSITIES",
    "DENSITY_CADENCE",
    "SELECTORS",
    "make_cutoff",
    "make_density",
    "make_go_explore",
    "make_replay_density",
    "make_selector",
]

# Refit cadence of each density model (appendix C): (optimisation steps between fits, samples per fit).
DENSITY_CADENCE: dict[str, tuple[int, int]] = {"kde": (1, 10_000), "flow": (2, 1_000), "rnd": (1, 256)}


def _get(cfg: Mapping[str, Any] | None, key: str, default: Any) -> Any:
    if cfg is None:
        return default
    value = cfg.get(key, default) if hasattr(cfg, "get") else getattr(cfg, key, default)
    return default if value is None else value


def _tuple(value: Any) -> tuple[int, ...]:
    return tuple(int(v) for v in value)


DENSITIES: dict[str, Callable[[Mapping[str, Any], int], DensityModel]] = {
    "kde": lambda cfg, dim: KDEDensity(
        kernel=str(_get(cfg, "kernel", "gaussian")), bandwidth=float(_get(cfg, "bandwidth", 0.1))
    ),
    "flow": lambda cfg, dim: FlowDensity(
        dim,
        num_transforms=int(_get(cfg, "num_transforms", 6)),
        hidden_features=_tuple(_get(cfg, "hidden_features", (256, 256))),
        lr=float(_get(cfg, "lr", 1e-3)),
    ),
    "rnd": lambda cfg, dim: RNDDensity(
        dim,
        hidden_features=_tuple(_get(cfg, "hidden_features", (256, 256))),
        out_features=int(_get(cfg, "out_features", 128)),
        lr=float(_get(cfg, "lr", 0.1)),
        weight_decay=float(_get(cfg, "weight_decay", 1e-5)),
    ),
}


def make_density(
    cfg_density: Mapping[str, Any] | None, goal_dim: int, device: torch.device | str = "cpu"
) -> DensityModel:
    """The density model named by ``cfg_density["name"]`` (default ``kde``) over ``goal_dim``-D goals.

    Example:
        >>> type(make_density({"name": "flow", "hidden_features": [32, 32]}, goal_dim=2)).__name__
        'FlowDensity'
    """
    name = str(_get(cfg_density, "name", "kde"))
    if name not in DENSITIES:
        raise ValueError(f"unknown density {name!r}: choose one of {sorted(DENSITIES)} (conf/density/)")
    return DENSITIES[name](cfg_density or {}, int(goal_dim)).to(device)


def make_replay_density(
    cfg_density: Mapping[str, Any] | None,
    replay: ReplayBuffer,
    goal_dim: int,
    device: torch.device | str = "cpu",
) -> ReplayDensity:
    """:func:`make_density` paired with its refit cadence (``fit_every``, ``fit_samples``) and entropy log."""
    name = str(_get(cfg_density, "name", "kde"))
    every, samples = DENSITY_CADENCE.get(name, (1, 10_000))
    return ReplayDensity(
        make_density(cfg_density, goal_dim, device),
        replay,
        fit_every=int(_get(cfg_density, "fit_every", every)),
        fit_samples=int(_get(cfg_density, "fit_samples", samples)),
        entropy_every=int(_get(cfg_density, "entropy_every", 250)),
        entropy_samples=int(_get(cfg_density, "entropy_samples", 500)),
    )


def make_cutoff(cfg_selector: Mapping[str, Any] | None, *, gamma: float, horizon: int) -> QCutoff:
    """The :class:`QCutoff` with the selector config's ``cutoff_*`` parameters."""
    return QCutoff(
        gamma,
        horizon,
        start=float(_get(cfg_selector, "cutoff_start", -3.0)),
        window=int(_get(cfg_selector, "cutoff_window", 10)),
        lower_at=float(_get(cfg_selector, "cutoff_lower_at", 0.7)),
        raise_at=float(_get(cfg_selector, "cutoff_raise_at", 0.3)),
        step=float(_get(cfg_selector, "cutoff_step", 1.0)),
    )


def make_go_explore(
    cfg_selector: Mapping[str, Any] | None, env_cfg: Mapping[str, Any] | None
) -> GoExploreTransform | None:
    """The go-explore transform if ``cfg_selector["go_explore"]`` (step ``env_cfg["go_explore"]``, 0.1),
    else ``None``. Append it to the training env after the goal-selection transform."""
    if not bool(_get(cfg_selector, "go_explore", False)):
        return None
    return GoExploreTransform(float(_get(env_cfg, "go_explore", 0.1)))


# -- selectors ---------------------------------------------------------------------------------------------
def _common(cfg: Mapping[str, Any], refs: dict[str, Any], *, default_cutoff: bool = True) -> dict[str, Any]:
    cutoff = None
    if bool(_get(cfg, "cutoff", default_cutoff)):
        agent = refs["agent"]
        if agent is None:
            raise ValueError("the cutoff needs the agent (its critic)")
        cutoff = make_cutoff(cfg, gamma=float(agent.loss.gamma), horizon=refs["horizon"])
    return {"cutoff": cutoff, "num_candidates": int(_get(cfg, "num_candidates", 100))}


def _density(refs: dict[str, Any]) -> ReplayDensity:
    return make_replay_density(refs["density_cfg"], refs["replay"], refs["goal_dim"], refs["device"])


def _env(cfg: Mapping[str, Any], refs: dict[str, Any]) -> GoalSelector:
    if bool(_get(cfg, "cutoff", False)):
        raise ValueError(
            "selector=env pursues the env's goal and has no candidates for a cutoff to remove: "
            "set selector.cutoff=false (go-explore is available: selector.go_explore=true)"
        )
    return EnvGoalSelector()


def _mega(cls: type) -> Callable[[Mapping[str, Any], dict[str, Any]], GoalSelector]:
    def build(cfg: Mapping[str, Any], refs: dict[str, Any]) -> GoalSelector:
        return cls(refs["replay"], refs["agent"], density=_density(refs), **_common(cfg, refs))

    return build


def _achieved(cfg: Mapping[str, Any], refs: dict[str, Any]) -> GoalSelector:
    return AchievedSelector(refs["replay"], refs["agent"], **_common(cfg, refs))


def _minq(cfg: Mapping[str, Any], refs: dict[str, Any]) -> GoalSelector:
    return MinQSelector(refs["replay"], refs["agent"], **_common(cfg, refs))


def _omega(cfg: Mapping[str, Any], refs: dict[str, Any]) -> GoalSelector:
    return OMEGASelector(
        refs["replay"],
        refs["agent"],
        density=_density(refs),
        bias=float(_get(cfg, "bias", -3.0)),
        kl_every=int(_get(cfg, "kl_every", 100)),
        kl_samples=int(_get(cfg, "kl_samples", 1000)),
        **_common(cfg, refs),
    )


def _goaldisc(cfg: Mapping[str, Any], refs: dict[str, Any]) -> GoalSelector:
    # The critic's shape comes from the config (plain values), never from the agent's modules.
    return GoalDiscSelector(
        refs["replay"],
        refs["agent"],
        obs_dim=refs["obs_dim"],
        goal_dim=refs["goal_dim"],
        hidden=_tuple(_get(cfg, "hidden", (512, 512, 512))),
        layer_norm=bool(_get(cfg, "layer_norm", True)),
        device=refs["device"],
        train_every=int(_get(cfg, "train_every", 250)),
        batch_size=int(_get(cfg, "batch_size", 100)),
        history=int(_get(cfg, "history", 200)),
        train_steps=int(_get(cfg, "train_steps", 1)),
        lr=float(_get(cfg, "lr", 1e-3)),
        **_common(cfg, refs, default_cutoff=False),
    )


def _entropy_gain(cfg: Mapping[str, Any], refs: dict[str, Any]) -> GoalSelector:
    density = _density(refs)
    model = density.model
    kde = model if isinstance(model, KDEDensity) else None
    return EntropyGainSelector(
        refs["replay"],
        refs["agent"],
        density=density,
        num_achieved=int(_get(cfg, "num_achieved", 10)),
        conditional_fit_every=int(_get(cfg, "conditional_fit_every", refs["horizon"])),
        conditional_samples=int(_get(cfg, "conditional_samples", 10_000)),
        kernel=str(_get(cfg, "kernel", kde.kernel if kde is not None else "gaussian")),
        bandwidth=float(_get(cfg, "bandwidth", kde.bandwidth if kde is not None else 0.1)),
        **_common(cfg, refs),
    )


SELECTORS: dict[str, Callable[[Mapping[str, Any], dict[str, Any]], GoalSelector]] = {
    "env": _env,
    "mega": _mega(MEGASelector),
    "omega": _omega,
    "diverse": _mega(DiverseSelector),
    "achieved": _achieved,
    "minq": _minq,
    "goaldisc": _goaldisc,
    "entropy_gain": _entropy_gain,
}


def make_selector(
    cfg_selector: Mapping[str, Any],
    *,
    replay: ReplayBuffer,
    agent: nn.Module | None,
    reward_fn: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None = None,
    density_cfg: Mapping[str, Any] | None = None,
    env_cfg: Mapping[str, Any] | None = None,
    obs_dim: int,
    goal_dim: int,
    device: torch.device | str | None = None,
) -> GoalSelector:
    """The goal selector named by ``cfg_selector["name"]``.

    Args:
        cfg_selector: the selector config (see the module docstring for its keys).

    Keyword Args:
        replay: the training replay buffer (candidates, density fits).
        agent: the :class:`~torchrl_mega.agent.GoalConditionedAgent` (Q cutoff, MinQ; its ``loss.gamma``
            sets the cutoff's floor). May be ``None`` for selectors that use no Q-values.
        reward_fn: the env's reward function; no current selector needs it (success is tracked by the
            goal-selection transform), accepted so that all selectors share one call.
        density_cfg: the density config (``conf/density``); default a KDE.
        env_cfg: the env config (``max_episode_steps``: the cutoff's ``T``, entropy gain's refit cadence).
        obs_dim, goal_dim: observation and goal sizes.
        device: where density models live. Defaults to the agent's device.

    Example:
        >>> import torch
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
        >>> cfg = {"name": "mega", "cutoff": False}
        >>> sel = make_selector(cfg, replay=rb, agent=None, obs_dim=2, goal_dim=2)
        >>> type(sel).__name__, sel.cutoff is None
        ('MEGASelector', True)
    """
    name = str(_get(cfg_selector, "name", "env"))
    if name not in SELECTORS:
        raise ValueError(f"unknown selector {name!r}: choose one of {sorted(SELECTORS)} (conf/selector/)")
    refs = {
        "replay": replay,
        "agent": agent,
        "reward_fn": reward_fn,
        "density_cfg": density_cfg,
        "horizon": int(_get(env_cfg, "max_episode_steps", 50)),
        "obs_dim": int(obs_dim),
        "goal_dim": int(goal_dim),
        "device": torch.device(device) if device is not None else module_device(agent),
    }
    return SELECTORS[name](cfg_selector, refs)
