"""``make_*`` factories: everything ``train.py`` builds, from its Hydra config."""

from __future__ import annotations

import inspect
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import Compose, DeviceCastTransform, EnvBase, SerialEnv, TransformedEnv
from torchrl.record.loggers import Logger, get_logger

from torchrl_mega import selection
from torchrl_mega.agent import (
    GoalConditionedAgent,
    GoalDDPGLoss,
    GoalTD3Loss,
    ObsGoalNormalizer,
    make_actor_critic,
)
from torchrl_mega.agent.agent import UPDATE_ORDERS
from torchrl_mega.agent.loss import TD3_CONVENTIONS
from torchrl_mega.config import check_config
from torchrl_mega.density.rnd import ACTIVATIONS, INITS
from torchrl_mega.envs import GoalEnvReward, make_torchrl_goal_env
from torchrl_mega.replay import MEPSampler, RFAABRatios, RFAABSampler, RFAABWriter
from torchrl_mega.selection import GoalSelectionTransform, GoalSelector
from torchrl_mega.training.progress import truncate_scalar_logs
from torchrl_mega.training.timing import PhaseTimer


class ConfigError(ValueError):
    """A configuration problem, reported as one line."""


def _env_kwargs(cfg: DictConfig) -> dict[str, Any]:
    kwargs = OmegaConf.to_container(cfg.env.kwargs, resolve=True) if cfg.env.kwargs else {}
    return {k: tuple(v) if isinstance(v, list) else v for k, v in kwargs.items()}


def make_reward_fn(cfg: DictConfig) -> GoalEnvReward:
    """The env's vectorised ``compute_reward`` as a torch function (made first: an ``env.kwargs`` entry
    the env refuses is a :class:`ConfigError` here)."""
    kwargs = _env_kwargs(cfg)
    try:
        return GoalEnvReward(cfg.env.id, offset=cfg.env.reward_offset, **kwargs)
    except TypeError as err:
        refused = [name for name in kwargs if repr(name) in str(err)]
        if not refused:
            raise
        raise ConfigError(f"env.kwargs.{refused[0]}: {cfg.env.id} does not take it ({err})") from None


def _env_factory(cfg: DictConfig) -> Callable[[], EnvBase]:
    env_id, kwargs = cfg.env.id, {**_env_kwargs(cfg), "max_episode_steps": int(cfg.env.max_episode_steps)}

    def make() -> EnvBase:
        return make_torchrl_goal_env(env_id, **kwargs)

    return make


def make_env(cfg: DictConfig, num_envs: int, device: str = "cpu") -> EnvBase:
    """``num_envs`` copies of the goal env in a :class:`~torchrl.envs.SerialEnv` (on 2 cores SerialEnv beats
    ParallelEnv; set ``train.parallel=true`` for ParallelEnv on bigger machines), or, with ``env.batched``
    (PointMaze's default), one native batched env on ``device`` (:class:`BatchedPointMazeEnv`: same specs,
    one vectorised torch step for all envs; ``train.parallel`` does not apply to it)."""
    if cfg.env.batched:
        from torchrl_mega.envs.pointmaze_torchrl import BatchedPointMazeEnv

        if cfg.env.id != "torchrl_mega/PointMaze-v0":
            raise ConfigError(
                f"env.batched=true: only torchrl_mega/PointMaze-v0 has a batched env, not {cfg.env.id!r}"
            )
        kwargs = _env_kwargs(cfg)
        unknown = sorted(set(kwargs) - set(BatchedPointMazeEnv.KWARGS))
        if unknown:
            raise ConfigError(
                f"env.kwargs {unknown} are not options of the batched PointMaze "
                f"({', '.join(BatchedPointMazeEnv.KWARGS)}); set env.batched=false for the gymnasium env"
            )
        return BatchedPointMazeEnv(
            num_envs, device=device, max_episode_steps=int(cfg.env.max_episode_steps), **kwargs
        )
    make = _env_factory(cfg)
    if cfg.train.parallel:
        from torchrl.envs import ParallelEnv

        env = ParallelEnv(num_envs, make)
    else:
        env = SerialEnv(num_envs, make)
    return env


def make_train_env(cfg: DictConfig, selector: GoalSelector, reward_fn) -> TransformedEnv:
    """Training envs with the goal-selection transform (behavioural goals, intrinsic success) and, if the
    selector config asks for it, go-explore (more epsilon for an env each time its goal is reached)."""
    env = make_env(cfg, cfg.train.num_envs)
    env.set_seed(int(cfg.seed))
    env = TransformedEnv(env, GoalSelectionTransform(selector, reward_fn))
    go_explore = selection.make_go_explore(
        OmegaConf.to_container(cfg.selector), OmegaConf.to_container(cfg.env)
    )
    if go_explore is not None:
        env.append_transform(go_explore)
    _check_replay_keys(cfg, env)
    return env


def _replay_keys(cfg: DictConfig) -> list[tuple[str, ...]] | None:
    keys = cfg.train.replay_keys
    return None if keys is None else [tuple(str(k).split(".")) for k in keys]


def _check_replay_keys(cfg: DictConfig, env: EnvBase) -> None:
    """A misspelt ``train.replay_keys`` entry is a config error now, not a KeyError in the loss later."""
    keys = _replay_keys(cfg)
    if keys is None:
        return

    def names(*specs) -> set[tuple[str, ...]]:
        return {(k,) if isinstance(k, str) else tuple(k) for spec in specs for k in spec.keys(True, True)}

    obs, done = env.full_observation_spec, env.full_done_spec
    known = names(obs, env.full_action_spec, done)
    known |= {("next", *k) for k in names(obs, env.full_reward_spec, done)}
    unknown = [".".join(k) for k in keys if k not in known]
    if unknown:
        valid = ", ".join(sorted(".".join(k) for k in known))
        raise ConfigError(
            f"train.replay_keys: {unknown} are not entries of the training transitions (they are: {valid}); "
            "fix the names or set train.replay_keys=null to store everything"
        )


def make_eval_env(cfg: DictConfig) -> EnvBase:
    """Evaluation envs: the plain goal env, whose policy input is the env's desired goal (a batched env is
    made on ``cfg.device`` itself, where the actor is)."""
    batched = cfg.env.batched
    env = make_env(cfg, cfg.train.eval_envs, device=str(cfg.device) if batched else "cpu")
    env.set_seed(int(cfg.seed) + 10_000)
    if str(cfg.device) != "cpu" and not batched:  # the actor lives on the device; the simulator on the host
        env = TransformedEnv(env, DeviceCastTransform(cfg.device))
    return env


def make_agent(cfg: DictConfig, env: EnvBase) -> GoalConditionedAgent:
    """Actor, critic, normaliser, DDPG or TD3 loss and their optimisers, on ``cfg.device``."""
    a = cfg.agent
    spec = env.observation_spec
    action_spec = env.action_spec
    max_action = float(action_spec.space.high.max())
    actor, critic, normalizer = make_actor_critic(
        spec["observation"].shape[-1],
        spec["desired_goal"].shape[-1],
        action_spec.shape[-1],
        max_action,
        hidden=tuple(a.hidden),
        layer_norm=bool(a.layer_norm),
        normalizer=ObsGoalNormalizer(
            spec["observation"].shape[-1] + spec["desired_goal"].shape[-1],
            eps=a.norm_eps,
            std_min=a.norm_std_min,
            prior_count=a.norm_prior_count,
        ),
    )
    actor, critic = actor.to(cfg.device), critic.to(cfg.device)
    common = {
        "gamma": a.gamma,
        "action_l2": a.action_l2,
        "max_action": max_action,
        "clip_target": a.clip_target,
    }
    if a.name == "ddpg":
        loss = GoalDDPGLoss(actor, critic, **common)
    elif a.name == "td3":
        loss = GoalTD3Loss(
            actor,
            critic,
            policy_noise=a.policy_noise,
            noise_clip=a.noise_clip,
            convention=a.convention,
            **common,
        )
    else:
        raise ConfigError(f"unknown agent {a.name!r}: use agent=ddpg or agent=td3")
    return GoalConditionedAgent(
        actor,
        critic,
        normalizer,
        loss,
        lr=a.lr,
        grad_clip=a.grad_clip,
        tau=a.tau,
        target_update_every=a.target_update_every,
        policy_delay=a.policy_delay,
        fused=a.fused_adam,
        compile=a.compile,
        compile_mode=a.compile_mode,
        update_order=a.update_order,
    ).to(cfg.device)


def make_relabeler(cfg: DictConfig, reward_fn) -> RFAABSampler:
    """The replay's sampler: rfaab relabeling of ``cfg.relabel`` (future-only until
    ``train.relabel_warmup_steps``) on uniform draws or, with ``train.mep=true``, on MEP's trajectory
    priorities (a TorchRL ``PrioritizedSampler``)."""
    try:
        ratios = RFAABRatios.parse(cfg.relabel)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    mep = None
    if cfg.train.mep:
        mep = MEPSampler(int(cfg.env.max_episode_steps), max_capacity=replay_capacity(cfg))
    return RFAABSampler(
        ratios,
        reward_fn,
        sampler=mep,
        terminate_on_success=cfg.env.terminate_on_success,
        future_only=cfg.train.relabel_warmup_steps > 0,
    )


# Numeric settings: key -> (integer?, the range in words, the range). Keys a config lacks (e.g. TD3's noise
# under agent=ddpg, OMEGA's bias under selector=mega) are skipped; those of _NULLABLE may be null.
_POSITIVE_INT = (True, ">= 1", lambda v: v >= 1)
_NATURAL = (True, ">= 0", lambda v: v >= 0)
_POSITIVE = (False, "> 0", lambda v: 0 < v < math.inf)
_NON_NEGATIVE = (False, ">= 0", lambda v: 0 <= v < math.inf)
_FINITE = (False, "finite", lambda v: math.isfinite(v))
_FRACTION = (False, "in [0, 1]", lambda v: 0 <= v <= 1)
_NUMBERS: dict[str, tuple[bool, str, Callable[[float], bool]]] = {
    "seed": (True, "in [0, 2^32)", lambda v: 0 <= v < 2**32),  # NumPy's seed range
    "torch_threads": _POSITIVE_INT,
    "env.max_episode_steps": _POSITIVE_INT,
    "env.reward_offset": _FINITE,
    "env.go_explore": _NON_NEGATIVE,
    "train.total_steps": _POSITIVE_INT,
    "train.num_envs": _POSITIVE_INT,
    "train.steps_per_batch": _POSITIVE_INT,
    "train.optimize_every": _POSITIVE_INT,
    "train.batch_size": _POSITIVE_INT,
    "train.min_buffer": _NATURAL,
    "train.random_steps": _NATURAL,
    "train.relabel_warmup_steps": _NATURAL,
    "train.buffer_size": _POSITIVE_INT,
    "train.eval_every": (True, ">= 0 (0: only the final evaluation)", lambda v: v >= 0),
    "train.eval_episodes": _POSITIVE_INT,
    "train.eval_envs": _POSITIVE_INT,
    "train.log_every": (True, ">= 0 (0: never)", lambda v: v >= 0),
    "train.success_threshold": (False, "in [0, 1]", lambda v: 0 <= v <= 1),
    "train.success_evals": (True, ">= 1", lambda v: v >= 1),
    "train.checkpoint_every": (True, ">= 0 (0: only the final checkpoint)", lambda v: v >= 0),
    "agent.lr": _POSITIVE,
    "agent.gamma": (False, "in [0, 1)", lambda v: 0 <= v < 1),
    "agent.tau": (False, "in (0, 1]", lambda v: 0 < v <= 1),
    "agent.grad_clip": _POSITIVE,
    "agent.action_l2": _NON_NEGATIVE,
    "agent.action_noise": _NON_NEGATIVE,
    "agent.epsilon": _FRACTION,
    "agent.target_update_every": _POSITIVE_INT,
    "agent.policy_delay": _POSITIVE_INT,
    "agent.policy_noise": _NON_NEGATIVE,
    "agent.noise_clip": _NON_NEGATIVE,
    "agent.norm_eps": _NON_NEGATIVE,
    "agent.norm_std_min": _NON_NEGATIVE,
    "agent.norm_prior_count": _NON_NEGATIVE,
    "selector.num_candidates": _POSITIVE_INT,
    "selector.cutoff_start": _FINITE,
    "selector.cutoff_window": _POSITIVE_INT,
    "selector.cutoff_lower_at": _FRACTION,
    "selector.cutoff_raise_at": _FRACTION,
    "selector.cutoff_step": _NON_NEGATIVE,
    "selector.bias": _FINITE,
    "selector.kl_every": _POSITIVE_INT,
    "selector.kl_samples": _POSITIVE_INT,
    "selector.train_every": _POSITIVE_INT,
    "selector.batch_size": _POSITIVE_INT,
    "selector.history": _POSITIVE_INT,
    "selector.train_steps": _POSITIVE_INT,
    "selector.lr": _POSITIVE,
    "selector.num_achieved": _POSITIVE_INT,
    "selector.conditional_fit_every": _POSITIVE_INT,
    "selector.conditional_samples": _POSITIVE_INT,
    "selector.bandwidth": _POSITIVE,
    "density.fit_every": _POSITIVE_INT,
    "density.fit_samples": _POSITIVE_INT,
    "density.entropy_every": (True, ">= 0 (0: never)", lambda v: v >= 0),
    "density.entropy_samples": _POSITIVE_INT,
    "density.bandwidth": _POSITIVE,
    "density.num_transforms": _POSITIVE_INT,
    "density.out_features": _POSITIVE_INT,
    "density.lr": _POSITIVE,
    "density.weight_decay": _NON_NEGATIVE,
}
_NULLABLE = (
    "torch_threads",
    "train.buffer_size",
    "agent.grad_clip",
    "env.reward_offset",
    "selector.conditional_fit_every",
    "selector.bandwidth",
)
# lists of layer widths
_WIDTHS = ("agent.hidden", "selector.hidden", "density.hidden_features")
# settings that name one of a few choices (null: the default, where allowed)
_CHOICES = {
    "density.kernel": ("gaussian", "exponential"),
    "selector.kernel": (None, "gaussian", "exponential"),
    "env.eval_success": ("final", "any"),
    "agent.compile_mode": (None, "default", "reduce-overhead", "max-autotune", "max-autotune-no-cudagraphs"),
    "agent.update_order": UPDATE_ORDERS,
    "agent.convention": TD3_CONVENTIONS,
    "density.activation": tuple(ACTIVATIONS),
    "density.init": INITS,
}
# what train.py can return to a sweeper (its run summary's keys)
OBJECTIVES = ("test_success", "best_test_success", "mean_test_success")
_ABSENT = object()


def number_problem(key: str, value: Any) -> str | None:
    """Why ``value`` is out of range for the numeric setting ``key`` (one line naming it), else ``None``."""
    if key not in _NUMBERS or (value is None and key in _NULLABLE):
        return None
    integer, words, within = _NUMBERS[key]
    number = isinstance(value, int) if integer else isinstance(value, int | float)
    if isinstance(value, bool) or not number or not within(value):  # (NaN fails every range)
        null = " or null" if key in _NULLABLE else ""
        return f"{key}={value!r}: must be {'an integer' if integer else 'a number'} {words}{null}"
    return None


def device_problem(device: str) -> str | None:
    """Why this machine cannot run on ``device`` (one line naming the setting), else ``None``."""
    try:
        parsed = torch.device(device)
    except (RuntimeError, TypeError):
        return f"device={device}: not a torch device: use device=cpu or device=cuda"
    if parsed.type == "cuda" and not torch.cuda.is_available():
        return f"device={device} but no CUDA device is visible: use device=cpu"
    if parsed.type == "cuda" and parsed.index is not None and parsed.index >= torch.cuda.device_count():
        return f"device={device}: this machine has {torch.cuda.device_count()} CUDA devices"
    if parsed.type == "mps" and not torch.backends.mps.is_available():
        return f"device={device} but MPS is not available: use device=cpu"
    if parsed.type not in ("cpu", "cuda", "mps"):
        return f"device={device}: runs use device=cpu, cuda or mps"
    return None


def env_kwargs_problem(cfg: DictConfig) -> str | None:
    """An ``env.kwargs`` entry the env's constructor does not take (one line), else ``None``; envs whose
    constructor takes any keyword are not checked."""
    kwargs = _env_kwargs(cfg)
    if not kwargs:
        return None
    if cfg.env.batched:
        from torchrl_mega.envs.pointmaze_torchrl import BatchedPointMazeEnv

        unknown = sorted(set(kwargs) - set(BatchedPointMazeEnv.KWARGS))
        if unknown:
            return (
                f"env.kwargs.{unknown[0]}: not an option of the batched PointMaze "
                f"({', '.join(BatchedPointMazeEnv.KWARGS)}); set env.batched=false for the gymnasium env"
            )
        return None
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    try:
        spec = gym.spec(cfg.env.id)
        creator = spec.entry_point if callable(spec.entry_point) else load_env_creator(spec.entry_point)
        parameters = inspect.signature(creator).parameters
    except Exception:  # an unknown id, an entry point that does not import: make_env reports it
        return None
    if any(p.kind is inspect.Parameter.VAR_KEYWORD for p in parameters.values()):
        return None
    known = [name for name, p in parameters.items() if p.kind is not inspect.Parameter.VAR_POSITIONAL]
    for name in kwargs:
        if name not in known:
            return (
                f"env.kwargs.{name}: not an argument of {cfg.env.id} (it takes {', '.join(known) or 'none'})"
            )
    return None


def validate_config(cfg: DictConfig) -> None:
    """Checks every key against the schemas (:func:`torchrl_mega.config.check_config`: Hydra's ``+key=``
    adds keys even to typed configs), the range of every numeric setting, the layer widths, the named
    choices, the device, the env's keyword arguments and the objective, and that the budget stores an
    episode per training env; raises a one-line :class:`ConfigError` naming the first bad value. (Types
    are the schemas' to enforce, when Hydra composes the config.)
    """
    try:
        check_config(cfg)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    for key in _NUMBERS:
        value = OmegaConf.select(cfg, key, default=_ABSENT)
        if value is not _ABSENT and (problem := number_problem(key, value)):
            raise ConfigError(problem)
    for key in _WIDTHS:
        node = OmegaConf.select(cfg, key, default=_ABSENT)
        if node is _ABSENT:
            continue
        widths = OmegaConf.to_container(node) if OmegaConf.is_list(node) else None
        if not widths or not all(isinstance(w, int) and not isinstance(w, bool) and w >= 1 for w in widths):
            raise ConfigError(
                f"{key}={widths or node!r}: must be a list of layer widths >= 1, e.g. [256,256]"
            )
    for key, choices in _CHOICES.items():
        value = OmegaConf.select(cfg, key, default=_ABSENT)
        if value is not _ABSENT and value not in choices:
            shown = ", ".join("null" if c is None else c for c in choices)
            raise ConfigError(f"{key}={value!r}: choose one of {shown}")
    selector = cfg.selector
    lower, upper = selector.get("cutoff_raise_at"), selector.get("cutoff_lower_at")
    if lower is not None and upper is not None and not lower < upper:
        raise ConfigError(
            f"selector.cutoff_raise_at={lower!r}: must be below selector.cutoff_lower_at={upper!r}"
        )
    objective = cfg.train.objective
    if objective not in OBJECTIVES:
        raise ConfigError(f"train.objective={objective!r}: choose one of {', '.join(OBJECTIVES)}")
    if problem := device_problem(str(cfg.device)) or env_kwargs_problem(cfg):
        raise ConfigError(problem)
    train, episodes = cfg.train, cfg.train.num_envs * cfg.env.max_episode_steps
    if train.total_steps < episodes:
        raise ConfigError(
            f"train.total_steps={train.total_steps} is less than one episode per training env "
            f"(train.num_envs={train.num_envs} x env.max_episode_steps={cfg.env.max_episode_steps} = "
            f"{episodes}): nothing would be stored"
        )
    if train.buffer_size is not None and train.buffer_size < episodes:
        raise ConfigError(
            f"train.buffer_size={train.buffer_size}: less than one episode per training env ({episodes})"
        )


def replay_capacity(cfg: DictConfig) -> int:
    """``train.buffer_size``, or (null) room for the whole run: the paper's buffer is unbounded."""
    if cfg.train.buffer_size:
        return int(cfg.train.buffer_size)
    return whole_run_capacity(cfg)


def whole_run_capacity(cfg: DictConfig | dict) -> int:
    """Room for every transition of a run of ``train.total_steps`` (and the envs' last episodes)."""
    train, env = cfg["train"], cfg["env"]
    return int(train["total_steps"] + env["max_episode_steps"] * train["num_envs"])


def make_replay(cfg: DictConfig, relabeler: RFAABSampler) -> TensorDictReplayBuffer:
    """The replay buffer: the episode Writer over a tensor storage, sampled by ``relabeler``
    (:func:`make_relabeler`)."""
    size = replay_capacity(cfg)  # (when a run outgrows it, the oldest episodes are overwritten)
    storage_device = cfg.device if cfg.train.replay_on_device else "cpu"
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(int(size), device=storage_device),
        sampler=relabeler,
        writer=RFAABWriter(store_keys=_replay_keys(cfg)),  # train.replay_keys: what learning reads
        batch_size=int(cfg.train.batch_size),
    )


def make_selector(
    cfg: DictConfig, *, replay, agent: GoalConditionedAgent, reward_fn, env: EnvBase
) -> GoalSelector:
    """The SELECT function of ``cfg.selector`` with its density model (``cfg.density``), its references to the
    replay buffer and the agent, and the env's sizes (``env`` is any env with the goal-env specs)."""
    spec = env.observation_spec
    try:
        return selection.make_selector(
            OmegaConf.to_container(cfg.selector, resolve=True),
            replay=replay,
            agent=agent,
            reward_fn=reward_fn,
            density_cfg=OmegaConf.to_container(cfg.density, resolve=True),
            env_cfg=OmegaConf.to_container(cfg.env, resolve=True),
            obs_dim=spec["observation"].shape[-1],
            goal_dim=spec["desired_goal"].shape[-1],
            device=cfg.device,
        )
    except ValueError as err:
        raise ConfigError(str(err)) from None


def make_collector(cfg: DictConfig, env: EnvBase, policy, collected: int = 0) -> Collector:
    """A TorchRL collector stepping every env once per batch row; random actions for the first
    ``train.random_steps`` env steps (counting those already collected before a resume)."""
    frames_per_batch = cfg.train.num_envs * cfg.train.steps_per_batch
    remaining = max(cfg.train.total_steps - collected, frames_per_batch)
    random_frames = max(cfg.train.random_steps - collected, 0)
    return Collector(
        env,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=remaining,
        init_random_frames=random_frames or None,
        policy_device=cfg.device,
        env_device="cpu",
        storing_device="cpu",
        auto_register_policy_transforms=False,
    )


def make_logger(cfg: DictConfig, run_dir: Path, step: int = 0) -> Logger:
    """The run's logger, continuing its logs at env step ``step`` (the checkpoint's; 0 for a fresh run): CSV
    rows written after it, by a run killed before its next checkpoint, are dropped first so that no step is
    logged twice."""
    backend = cfg.logger.backend
    kwargs: dict[str, Any] = {}
    if backend == "wandb":
        kwargs["wandb_kwargs"] = dict(cfg.logger.wandb_kwargs or {})
    try:
        if backend == "csv":
            truncate_scalar_logs(Path(run_dir) / "logs", step)
        return get_logger(backend, logger_name=str(run_dir), experiment_name="logs", **kwargs)
    except ImportError as err:
        raise ConfigError(f"logger={backend} needs its package ({err}): pip install '.[{backend}]'") from None
    except OSError as err:
        raise ConfigError(f"cannot write the logs under {run_dir}: {err.strerror or err}") from None


def make_timer(cfg: DictConfig, train_env: EnvBase, env_steps: int = 0) -> PhaseTimer:
    """The step-time breakdown of ``train.timing=true`` (a no-op timer otherwise): goal selection, which
    runs inside the training envs' resets, is reported apart from the env's own time."""
    transform = train_env.transform
    transforms = list(transform) if isinstance(transform, Compose) else [transform]
    select = next(t for t in transforms if isinstance(t, GoalSelectionTransform))
    timer = PhaseTimer(enabled=cfg.train.timing, device=cfg.device, env_steps=env_steps)
    timer.time_calls(select.selector, "select", "selection", inside="env")  # resets run in the collector
    return timer
