"""Building selectors, density models and go-explore from (Hydra) config mappings.

The settings and their defaults are the schemas of :mod:`torchrl_mega.config` (``SelectorConfig``,
``OMEGAConfig``, ``GoalDiscConfig``, ``EntropyGainConfig``, ``OMEGAEntropyGainConfig``; ``KDEConfig``,
``FlowConfig``, ``RNDConfig``): a partial mapping is completed with them, and a key they lack is an error.
From the env config the factories read ``max_episode_steps`` (T: the cutoff's horizon, entropy gain's refit
cadence; 50 if absent) and ``go_explore`` (the epsilon step).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import torch
from torch import nn
from torchrl.data import ReplayBuffer

from torchrl_mega.config import EnvConfig, structured
from torchrl_mega.density import DensityModel, FlowDensity, KDEDensity, RNDDensity
from torchrl_mega.selection.base import EnvGoalSelector, GoalSelector
from torchrl_mega.selection.cutoff import QCutoff
from torchrl_mega.selection.entropy_gain import EntropyGainSelector
from torchrl_mega.selection.go_explore import GoExploreTransform
from torchrl_mega.selection.goal_disc import GoalDiscSelector
from torchrl_mega.selection.omega import OMEGAEntropyGainSelector, OMEGASelector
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
    "SELECTORS",
    "make_cutoff",
    "make_density",
    "make_go_explore",
    "make_replay_density",
    "make_selector",
]


def _tuple(value: Any) -> tuple[int, ...]:
    return tuple(int(v) for v in value)


DENSITIES: dict[str, Callable[[Any, int], DensityModel]] = {
    "kde": lambda cfg, dim: KDEDensity(kernel=cfg.kernel, bandwidth=cfg.bandwidth),
    "flow": lambda cfg, dim: FlowDensity(
        dim, num_transforms=cfg.num_transforms, hidden_features=_tuple(cfg.hidden_features), lr=cfg.lr
    ),
    "rnd": lambda cfg, dim: RNDDensity(
        dim,
        hidden_features=_tuple(cfg.hidden_features),
        out_features=cfg.out_features,
        lr=cfg.lr,
        weight_decay=cfg.weight_decay,
        activation=cfg.activation,
        normalize=cfg.normalize,
        init=cfg.init,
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
    cfg = structured("density", cfg_density, default="kde")
    return DENSITIES[cfg.name](cfg, int(goal_dim)).to(device)


def make_replay_density(
    cfg_density: Mapping[str, Any] | None,
    replay: ReplayBuffer,
    goal_dim: int,
    device: torch.device | str = "cpu",
) -> ReplayDensity:
    """:func:`make_density` paired with its refit cadence (``fit_every``, ``fit_samples``) and entropy log."""
    cfg = structured("density", cfg_density, default="kde")
    return ReplayDensity(
        make_density(cfg, goal_dim, device),
        replay,
        fit_every=cfg.fit_every,
        fit_samples=cfg.fit_samples,
        entropy_every=cfg.entropy_every,
        entropy_samples=cfg.entropy_samples,
    )


def make_cutoff(cfg_selector: Mapping[str, Any] | None, *, gamma: float, horizon: int) -> QCutoff:
    """The :class:`QCutoff` with the selector config's ``cutoff_*`` parameters (default: MEGA's)."""
    cfg = structured("selector", cfg_selector, default="mega")
    return QCutoff(
        gamma,
        horizon,
        start=cfg.cutoff_start,
        window=cfg.cutoff_window,
        lower_at=cfg.cutoff_lower_at,
        raise_at=cfg.cutoff_raise_at,
        step=cfg.cutoff_step,
    )


def make_go_explore(
    cfg_selector: Mapping[str, Any] | None, env_cfg: Mapping[str, Any] | None
) -> GoExploreTransform | None:
    """The go-explore transform if ``cfg_selector["go_explore"]`` (step ``env_cfg["go_explore"]``), else
    ``None``. Append it to the training env after the goal-selection transform."""
    if not structured("selector", cfg_selector, default="env").go_explore:
        return None
    return GoExploreTransform(float((env_cfg or {}).get("go_explore", EnvConfig.go_explore)))


# -- selectors ---------------------------------------------------------------------------------------------
def _common(cfg: Any, refs: dict[str, Any]) -> dict[str, Any]:
    cutoff = None
    if cfg.cutoff:
        agent = refs["agent"]
        if agent is None:
            raise ValueError("the cutoff needs the agent (its critic)")
        cutoff = make_cutoff(cfg, gamma=float(agent.loss.gamma), horizon=refs["horizon"])
    return {"cutoff": cutoff, "num_candidates": cfg.num_candidates}


def _density(refs: dict[str, Any]) -> ReplayDensity:
    return make_replay_density(refs["density_cfg"], refs["replay"], refs["goal_dim"], refs["device"])


def _env(cfg: Any, refs: dict[str, Any]) -> GoalSelector:
    if cfg.cutoff:
        raise ValueError(
            "selector=env pursues the env's goal and has no candidates for a cutoff to remove: "
            "set selector.cutoff=false (go-explore is available: selector.go_explore=true)"
        )
    return EnvGoalSelector()


def _mega(cls: type) -> Callable[[Any, dict[str, Any]], GoalSelector]:
    def build(cfg: Any, refs: dict[str, Any]) -> GoalSelector:
        return cls(refs["replay"], refs["agent"], density=_density(refs), **_common(cfg, refs))

    return build


def _achieved(cfg: Any, refs: dict[str, Any]) -> GoalSelector:
    return AchievedSelector(refs["replay"], refs["agent"], **_common(cfg, refs))


def _minq(cfg: Any, refs: dict[str, Any]) -> GoalSelector:
    return MinQSelector(refs["replay"], refs["agent"], **_common(cfg, refs))


def _alpha(cfg: Any) -> dict[str, Any]:
    """OMEGA's alpha settings (selector=omega, selector=omega_entropy_gain)."""
    return {"bias": cfg.bias, "kl_every": cfg.kl_every, "kl_samples": cfg.kl_samples}


def _omega(cfg: Any, refs: dict[str, Any]) -> GoalSelector:
    return OMEGASelector(
        refs["replay"], refs["agent"], density=_density(refs), **_alpha(cfg), **_common(cfg, refs)
    )


def _goaldisc(cfg: Any, refs: dict[str, Any]) -> GoalSelector:
    # The critic's shape comes from the config (plain values), never from the agent's modules.
    return GoalDiscSelector(
        refs["replay"],
        refs["agent"],
        obs_dim=refs["obs_dim"],
        goal_dim=refs["goal_dim"],
        hidden=_tuple(cfg.hidden),
        layer_norm=cfg.layer_norm,
        device=refs["device"],
        train_every=cfg.train_every,
        batch_size=cfg.batch_size,
        history=cfg.history,
        train_steps=cfg.train_steps,
        lr=cfg.lr,
        **_common(cfg, refs),
    )


def _gain(
    cfg: Any, refs: dict[str, Any], kde_names: tuple[str, str] = ("kernel", "bandwidth")
) -> dict[str, Any]:
    """The entropy-gain selectors' arguments; their conditional KDEs' kernel and bandwidth (passed as
    ``kde_names``) are the config's, else the achieved-goal KDE's, else Gaussian, 0.1, and the conditional's
    refit cadence defaults to the episode length T."""
    density = _density(refs)
    kde = density.model if isinstance(density.model, KDEDensity) else None
    return {
        "density": density,
        "num_achieved": cfg.num_achieved,
        "conditional_fit_every": cfg.conditional_fit_every or refs["horizon"],
        "conditional_samples": cfg.conditional_samples,
        kde_names[0]: cfg.kernel or (kde.kernel if kde is not None else "gaussian"),
        kde_names[1]: cfg.bandwidth or (kde.bandwidth if kde is not None else 0.1),
        **_common(cfg, refs),
    }


def _entropy_gain(cfg: Any, refs: dict[str, Any]) -> GoalSelector:
    return EntropyGainSelector(refs["replay"], refs["agent"], **_gain(cfg, refs))


def _omega_entropy_gain(cfg: Any, refs: dict[str, Any]) -> GoalSelector:
    # the config's kernel / bandwidth are the conditional KDEs' (as in selector=entropy_gain); p_dg's follow
    # the achieved-goal KDE (as in selector=omega)
    kwargs = _gain(cfg, refs, ("conditional_kernel", "conditional_bandwidth"))
    return OMEGAEntropyGainSelector(refs["replay"], refs["agent"], **kwargs, **_alpha(cfg))


SELECTORS: dict[str, Callable[[Any, dict[str, Any]], GoalSelector]] = {
    "env": _env,
    "mega": _mega(MEGASelector),
    "omega": _omega,
    "diverse": _mega(DiverseSelector),
    "achieved": _achieved,
    "minq": _minq,
    "goaldisc": _goaldisc,
    "entropy_gain": _entropy_gain,
    "omega_entropy_gain": _omega_entropy_gain,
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
        cfg_selector: the selector config: ``name`` and any settings of its schema
            (:mod:`torchrl_mega.config`); the others keep their defaults.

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
    cfg = structured("selector", cfg_selector, default="env")
    refs = {
        "replay": replay,
        "agent": agent,
        "reward_fn": reward_fn,
        "density_cfg": density_cfg,
        "horizon": int((env_cfg or {}).get("max_episode_steps") or 50),
        "obs_dim": int(obs_dim),
        "goal_dim": int(goal_dim),
        "device": torch.device(device) if device is not None else module_device(agent),
    }
    return SELECTORS[cfg.name](cfg, refs)
