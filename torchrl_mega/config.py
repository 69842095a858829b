"""The typed configuration: one schema per config group, the single home of every default.

Each dataclass is a Hydra structured config registered in Hydra's ``ConfigStore`` (:func:`register_configs`):
``conf/config.yaml`` starts from :class:`TrainConfig`'s root schema ``base_config`` and each group option
(``conf/selector/mega.yaml``, ``conf/agent/td3.yaml``, ...) from its group's schema (``schema_mega``,
``schema_td3``, ...), so the YAML files only say what differs from these defaults, and a misspelt key, in a
file or on the command line (``train.totl_steps=5``, ``+train.totl_steps=5``), fails when Hydra composes the
config. Free-form entries are only ``env.kwargs`` (the env constructor's keyword arguments) and ``search``
(values a sweeper sets and presets interpolate).

The factories (:func:`torchrl_mega.selection.make_selector`, :func:`torchrl_mega.selection.make_density`)
read these schemas too: a partial mapping such as ``{"name": "mega", "cutoff": False}`` is completed with
them (:func:`structured`), and an unknown key is a one-line error.

Example:
    >>> cfg = structured("selector", {"name": "omega", "bias": -2.0})
    >>> cfg.bias, cfg.num_candidates, cfg.cutoff_start
    (-2.0, 100, -3.0)
    >>> structured("density", {"name": "flow"}).fit_every
    2
    >>> structured("selector", {"name": "mega", "num_candidate": 10})
    Traceback (most recent call last):
    ...
    ValueError: selector.num_candidate: not a setting of selector=mega (did you mean num_candidates? ...)
"""

from __future__ import annotations

import dataclasses
import difflib
import typing
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Optional  # noqa: UP035  (OmegaConf reads Optional[...] annotations)

from omegaconf import MISSING, DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

# ruff: noqa: UP045  (OmegaConf 2.3 does not read ``X | None`` annotations)


# -- selector: the SELECT function (Algorithm 2 and the baselines) -------------------------------------------
@dataclass
class SelectorConfig:
    """Settings every candidate-based selector shares: candidates, the Q cutoff (appendix C) and
    go-explore."""

    name: str = MISSING
    cutoff: bool = True  # Q cutoff on candidates (ablation D.4: selector.cutoff=false)
    go_explore: bool = True  # extra epsilon env.go_explore per step the goal was reached (ablation: false)
    num_candidates: int = 100  # N achieved goals drawn per resetting env
    cutoff_start: float = -3.0  # initial and highest cutoff
    cutoff_window: int = 10  # sliding window of finished training episodes (cleared when the cutoff moves)
    cutoff_lower_at: float = 0.7  # intrinsic success >= this lowers the cutoff by cutoff_step ...
    cutoff_raise_at: float = 0.3  # ... <= this raises it
    cutoff_step: float = 1.0


@dataclass
class EnvSelectorConfig:
    """The env's own goal (HER): no candidates, so no cutoff; go-explore only if asked for."""

    name: str = "env"
    cutoff: bool = False
    go_explore: bool = False


@dataclass
class OMEGAConfig(SelectorConfig):
    name: str = "omega"
    bias: float = -3.0  # b in alpha = 1 / max(b + KL(p_dg || p_ag), 1), the same for every env
    kl_every: int = 100  # optimisation steps between refits of the desired-goal KDE (and alpha)
    kl_samples: int = 1000  # past desired goals per refit / Monte Carlo KL estimate


@dataclass
class GoalDiscConfig(SelectorConfig):
    name: str = "goaldisc"
    cutoff: bool = False  # the paper uses none with GoalDisc
    train_every: int = 250  # optimisation steps between discriminator trainings (from the first step)
    batch_size: int = 100  # episodes per training batch (training waits for more), with replacement ...
    history: int = 200  # ... from the ring of this many most recent training episodes
    train_steps: int = 1  # Adam steps per training
    lr: float = 1e-3
    # the critic's architecture (conf/selector/goaldisc.yaml interpolates agent.hidden / agent.layer_norm)
    hidden: list[int] = field(default_factory=lambda: [512, 512, 512])
    layer_norm: bool = True


@dataclass
class EntropyGainConfig(SelectorConfig):
    name: str = "entropy_gain"
    num_achieved: int = 10  # K potential achieved goals per candidate (one is the candidate itself)
    conditional_fit_every: Optional[int] = None  # refits of the two KDEs (null: env.max_episode_steps)
    conditional_samples: int = 10_000  # (behavioural, achieved) pairs per refit
    kernel: Optional[str] = None  # null: the density's (KDE) kernel, else gaussian
    bandwidth: Optional[float] = None  # null: the density's (KDE) bandwidth, else 0.1


@dataclass
class OMEGAEntropyGainConfig(OMEGAConfig, EntropyGainConfig):
    """OMEGA's alpha (bias, kl_every, kl_samples) with entropy-gain picks (num_achieved, conditional_*);
    ``kernel`` / ``bandwidth`` are the conditional KDEs', as in selector=entropy_gain (p_dg takes the
    density's, as in selector=omega)."""

    name: str = "omega_entropy_gain"


SELECTOR_SCHEMAS: dict[str, type] = {
    "env": EnvSelectorConfig,
    "mega": SelectorConfig,
    "omega": OMEGAConfig,
    "diverse": SelectorConfig,
    "achieved": SelectorConfig,
    "minq": SelectorConfig,
    "goaldisc": GoalDiscConfig,
    "entropy_gain": EntropyGainConfig,
    "omega_entropy_gain": OMEGAEntropyGainConfig,
}


# -- density: the achieved-goal density model (appendix C) --------------------------------------------------
@dataclass
class DensityConfig:
    """Refit cadence and the achieved-goal entropy log, shared by all density models."""

    name: str = MISSING
    fit_every: int = 1  # optimisation steps between refits
    fit_samples: int = 10_000  # stored achieved goals per refit (drawn with replacement)
    entropy_every: int = 250  # fits between achieved-goal entropy estimates (logged as ag_entropy)
    entropy_samples: int = 500


@dataclass
class KDEConfig(DensityConfig):
    name: str = "kde"
    kernel: str = "gaussian"  # or exponential
    bandwidth: float = 0.1  # in the z-scored space (scikit-learn's default of 1.0 is not the paper's)


@dataclass
class FlowConfig(DensityConfig):
    name: str = "flow"
    fit_every: int = 2
    fit_samples: int = 1000
    num_transforms: int = 6  # 3 pairs of alternating affine couplings
    hidden_features: list[int] = field(default_factory=lambda: [256, 256])  # each coupling's MLP
    lr: float = 1e-3


@dataclass
class RNDConfig(DensityConfig):
    name: str = "rnd"
    fit_samples: int = 256
    hidden_features: list[int] = field(default_factory=lambda: [256, 256])  # target and predictor MLPs
    out_features: int = 128  # embedding size (not given by the paper)
    lr: float = 0.1
    weight_decay: float = 1e-5
    activation: str = "gelu"  # or relu (the reference's code; density=rnd_reference)
    normalize: bool = True  # z-score the goals with running statistics (the reference: raw goals)
    init: str = "default"  # PyTorch's Linear init, or orthogonal (the reference: orthogonal, zero biases)


DENSITY_SCHEMAS: dict[str, type] = {"kde": KDEConfig, "flow": FlowConfig, "rnd": RNDConfig}


# -- agent: DDPG / TD3 with the tricks of Plappert et al. (appendix C) ---------------------------------------
@dataclass
class DDPGConfig:
    name: str = "ddpg"
    hidden: list[int] = field(default_factory=lambda: [512, 512, 512])  # 3 x (Linear -> LayerNorm -> GELU)
    layer_norm: bool = True
    gamma: float = 0.98
    lr: float = 1e-3  # Adam, actor and critic
    action_l2: float = 0.1  # on the unscaled actor output
    grad_clip: Optional[float] = 5.0  # gradient value clipping (null: none)
    tau: float = 0.05  # Polyak coefficient ...
    target_update_every: int = 40  # ... applied every 40 optimisation steps
    clip_target: bool = True  # Bellman targets in [-1/(1-gamma), 0]
    action_noise: float = 0.1  # Gaussian, in units of max_action
    epsilon: float = 0.1  # epsilon-random actions (go-explore adds to it per env)
    policy_delay: int = 1
    # sequential: critic step, then the actor against the updated critic (the reference); joint: both losses,
    # one backward (TorchRL's sota DDPG; the actor trains against the critic of one step earlier)
    update_order: str = "sequential"
    # Adam's fused kernel (float-rounding equal to its loop); false: its foreach kernel, bit-equal
    fused_adam: bool = True
    # torch.compile of the losses (forward and backward): 13-40 s to compile (a C++ compiler on CPU), then
    # faster (docs/RESULTS.md, "Speed"); compile_mode: torch.compile's mode (reduce-overhead: CUDA graphs)
    compile: bool = False
    compile_mode: Optional[str] = None
    norm_eps: float = 1e-8  # normaliser: z-score with sqrt(var + norm_eps) ...
    # ... floored at this std: 0, none, as the paper's code (Plappert et al. floor it at 0.01: without a floor
    # a goal coordinate the env never varies, FetchPush's heights, is scaled by ~1e4 and relabeled goals
    # stop looking like real ones; cpu_fetch_push sets 0.01)
    norm_std_min: float = 0.0
    # the running statistics start from a prior (mean 0, variance 1) of this weight, as the reference's
    norm_prior_count: float = 1e-4


@dataclass
class TD3Config(DDPGConfig):
    """TD3 (Fujimoto et al., 2018) on DDPG's base: policy delay, target smoothing, doubled target interval."""

    name: str = "td3"
    policy_delay: int = 2
    target_update_every: int = 80
    policy_noise: float = 0.1  # target smoothing noise, units of max_action
    noise_clip: float = 0.3
    # reference: target action from the online actor (+ clipped noise), actor loss -min(Q1, Q2);
    # torchrl: a target actor and -Q1 (Fujimoto et al., TorchRL's TD3Loss)
    convention: str = "reference"


AGENT_SCHEMAS: dict[str, type] = {"ddpg": DDPGConfig, "td3": TD3Config}


# -- env --------------------------------------------------------------------------------------------------
@dataclass
class EnvConfig:
    name: str = MISSING  # the conf/env file's name
    id: str = MISSING  # the gymnasium id
    kwargs: dict[str, Any] = field(default_factory=dict)  # the env constructor's keyword arguments
    batched: bool = False  # PointMaze: BatchedPointMazeEnv, all envs in one vectorised torch env
    max_episode_steps: int = 50
    terminate_on_success: bool = False  # mazes: first-visit success ends bootstrapping; Fetch: never done
    eval_success: str = "final"  # test success of an episode: its final step's (final) or any step's (any)
    reward_offset: Optional[float] = 0.0  # added to the env's reward (gymnasium-robotics mazes: -1)
    go_explore: float = 0.1  # go-explore's epsilon step (Antmaze 0.01)


# -- logger -----------------------------------------------------------------------------------------------
@dataclass
class LoggerConfig:
    backend: str = "csv"  # csv, tensorboard, wandb (pip install '.[tensorboard]' / '.[wandb]')
    wandb_kwargs: Optional[dict[str, Any]] = None


# -- the run ----------------------------------------------------------------------------------------------
@dataclass
class TrainLoopConfig:
    total_steps: int = 2_500_000  # environment steps, counted across parallel envs
    num_envs: int = 4  # training envs, stepped in a SerialEnv (train.parallel=true: ParallelEnv)
    parallel: bool = False
    steps_per_batch: int = 1  # env steps per env per collector batch
    optimize_every: int = 1  # one optimisation step every n env steps (all envs counted)
    batch_size: int = 2000
    min_buffer: int = 2500  # no optimisation before this many stored transitions
    random_steps: int = 5000  # policy warm-up: uniform random actions
    relabel_warmup_steps: int = 25_000  # future-only relabeling until then
    mep: bool = False  # MEP baseline: sample trajectories by entropy-based priority (appendix C)
    buffer_size: Optional[int] = None  # null: the whole run fits (the paper's buffer is unbounded)
    replay_on_device: bool = False  # keep the replay storage on `device`
    # What the replay stores per transition ("next.x" is ("next", "x")): what the losses, the relabeling,
    # the selectors and the metrics read; the transforms' per-step bookkeeping stays out, so every replay
    # sample gathers fewer fields. null: store everything.
    replay_keys: Optional[list[str]] = field(
        default_factory=lambda: [
            "observation", "desired_goal", "achieved_goal", "env_goal", "action", "next.observation",
            "next.desired_goal", "next.achieved_goal", "next.reward", "next.done", "next.terminated",
        ]
    )  # fmt: skip
    eval_every: int = 5000
    eval_episodes: int = 30
    eval_envs: int = 10
    log_every: int = 5000
    checkpoint_every: int = 100_000
    checkpoint_replay: bool = True  # include the replay buffer in checkpoints (needed to resume exactly)
    progress: bool = True  # tqdm bar
    timing: bool = False  # log each phase's share of the wall time (time_share_env, _optimisation, ...)
    objective: str = "test_success"  # what train.py returns to sweepers: test_success, best_ / mean_...
    # This project's success rule (neither the paper nor the reference stops a run early): test success >=
    # success_threshold on success_evals consecutive evaluations (the summary's solved_at);
    # stop_at_success=true ends the run there instead of at total_steps
    stop_at_success: bool = False
    success_threshold: float = 0.9
    success_evals: int = 3


@dataclass
class TrainConfig:
    """The root: the group nodes (filled by the group options, each on its own schema), the run's settings."""

    agent: Any = MISSING
    selector: Any = MISSING
    density: Any = MISSING
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    env: EnvConfig = field(default_factory=EnvConfig)
    seed: int = 0
    device: str = "cpu"  # cuda: networks, optimisation and relabeling on the GPU (simulators on the CPU)
    torch_threads: Optional[int] = None  # set e.g. 1 when several runs share a machine
    # rfaab_R_F_A_A_B ratios (Real, Future, Actual, Achieved, Behavioural), future_K or real: a value,
    # not a group, so that any of the 324 names of the appendix's random search can be given
    relabel: str = "rfaab_1_4_3_1_1"
    resume: Optional[str] = None  # a run directory to continue from its last checkpoint
    train: TrainLoopConfig = field(default_factory=TrainLoopConfig)
    search: Optional[dict[str, Any]] = None  # free values for sweepers (conf/experiment/search_*.yaml)


GROUP_SCHEMAS: dict[str, dict[str, type]] = {
    "selector": SELECTOR_SCHEMAS,
    "density": DENSITY_SCHEMAS,
    "agent": AGENT_SCHEMAS,
}


def register_configs() -> None:
    """Stores the schemas in Hydra's ``ConfigStore``: ``base_config`` (the root) and ``schema_<name>`` in
    each group, which ``conf/`` files list first in their defaults. Idempotent; importing this module calls
    it (``train.py`` and :func:`torchrl_mega.training.compose_config` import it)."""
    from hydra.core.config_store import ConfigStore

    store = ConfigStore.instance()
    store.store(name="base_config", node=TrainConfig)
    for group, schemas in GROUP_SCHEMAS.items():
        for name, schema in schemas.items():
            store.store(group=group, name=f"schema_{name}", node=schema)
    store.store(group="logger", name="schema_logger", node=LoggerConfig)


def schema_for(group: str, name: str) -> type:
    """The dataclass of option ``name`` of ``group``; a one-line ``ValueError`` for an unknown name."""
    schemas = GROUP_SCHEMAS[group]
    if name not in schemas:
        raise ValueError(f"unknown {group} {name!r}: choose one of {sorted(schemas)} (conf/{group}/)")
    return schemas[name]


def structured(
    group: str, cfg: Mapping[str, Any] | DictConfig | None, default: str | None = None
) -> DictConfig:
    """``cfg`` (a partial mapping, a composed config node or ``None``) completed with the defaults of its
    option's schema (the option named by ``cfg["name"]``, else ``default``), type-checked; an unknown key
    or a wrong type is a one-line ``ValueError``."""
    values = OmegaConf.to_container(cfg, resolve=True) if OmegaConf.is_config(cfg) else dict(cfg or {})
    name = values.get("name") or default
    if name is None:
        raise ValueError(f"{group}: no name given (e.g. {group}.name={sorted(GROUP_SCHEMAS[group])[0]})")
    schema = schema_for(group, str(name))
    known = [f.name for f in dataclasses.fields(schema)]
    unknown = [k for k in values if k not in known]
    if unknown:
        key = unknown[0]
        raise ValueError(f"{group}.{key}: not a setting of {group}={name} ({did_you_mean(key, known)})")
    try:
        return OmegaConf.merge(OmegaConf.structured(schema), {**values, "name": name})
    except OmegaConfBaseException as err:
        raise ValueError(f"{group}={name}: {str(err).splitlines()[0]}") from None


# entries whose keys are free: the env constructor's keyword arguments, values for sweepers
FREE_FORM = ("env.kwargs", "search", "logger.wandb_kwargs")


def field_types(schema: type) -> dict[str, Any]:
    """A schema's settings and their types."""
    return typing.get_type_hints(schema)


def _walk(values: Mapping[str, Any], schema: type, prefix: str, out: list[tuple[str, list[str]]]) -> None:
    """Appends ``(dotted key, the settings it could have meant)`` for each key of ``values`` that ``schema``
    lacks, recursing into nested schemas and into group nodes (their option's schema, by ``name``)."""
    hints = field_types(schema)
    for key, value in values.items():
        path = f"{prefix}{key}"
        if key not in hints:
            out.append((path, [f"{prefix}{k}" for k in hints]))
            continue
        if path in FREE_FORM or not isinstance(value, Mapping):
            continue
        hint = hints[key]
        if dataclasses.is_dataclass(hint):
            _walk(value, hint, f"{path}.", out)
        elif key in GROUP_SCHEMAS and not prefix and str(value.get("name")) in GROUP_SCHEMAS[key]:
            _walk(value, GROUP_SCHEMAS[key][str(value["name"])], f"{path}.", out)


def did_you_mean(key: str, known: list[str]) -> str:
    """The closest of ``known`` to a misspelt ``key``, in words, and where every setting is."""
    leaf = {k.rsplit(".", 1)[-1]: k for k in known}
    close = difflib.get_close_matches(key.rsplit(".", 1)[-1], list(leaf), n=1, cutoff=0.7)
    where = "every setting with its default: torchrl_mega/config.py"
    if close:
        return f"did you mean {leaf[close[0]]}? {where}"
    return f"the settings there: {', '.join(known)}; {where}"


def check_config(cfg: Mapping[str, Any] | DictConfig) -> None:
    """Raises a one-line ``ValueError`` for the first key of a whole run config that no schema has (Hydra's
    ``+key=value`` adds keys even to structured configs), with the closest setting's name."""
    values = OmegaConf.to_container(cfg, resolve=False) if OmegaConf.is_config(cfg) else dict(cfg)
    unknown: list[tuple[str, list[str]]] = []
    _walk({k: v for k, v in values.items() if k != "hydra"}, TrainConfig, "", unknown)
    if unknown:
        key, known = unknown[0]
        raise ValueError(f"{key}: not a setting ({did_you_mean(key, known)})")


def structure_config(cfg: Mapping[str, Any] | DictConfig) -> DictConfig:
    """A whole run config (e.g. one stored in a checkpoint) on its schemas: checked as :func:`check_config`,
    every default filled in (settings added since it was saved get theirs), types enforced."""
    check_config(cfg)
    values = OmegaConf.to_container(cfg, resolve=False) if OmegaConf.is_config(cfg) else dict(cfg)
    root = OmegaConf.structured(TrainConfig)
    for group in GROUP_SCHEMAS:
        if group in values:
            root[group] = structured(group, values[group])
    try:
        return OmegaConf.merge(root, values)
    except OmegaConfBaseException as err:
        raise ValueError(str(err).splitlines()[0]) from None


register_configs()  # on import: composing conf/ (train.py, hydra.compose in tests or notebooks) needs them
