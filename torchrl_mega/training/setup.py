"""Run set-up: seeding, threads, the checks a run directory needs, and what ``resume=`` means."""

from __future__ import annotations

import logging
import os
import random
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.core.override_parser.overrides_parser import OverridesParser
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import TransformedEnv

from torchrl_mega.agent import GoalConditionedAgent
from torchrl_mega.config import structure_config
from torchrl_mega.envs.transforms import TruncateFirstEpisodes
from torchrl_mega.replay import RFAABWriter
from torchrl_mega.training.checkpoint import find_checkpoint
from torchrl_mega.training.factories import (
    ConfigError,
    replay_capacity,
    validate_config,
    whole_run_capacity,
)
from torchrl_mega.training.guard import holds_checkpoint, requeued, run_dir_problem
from torchrl_mega.training.progress import RunProgress

CONF_DIR = Path(__file__).resolve().parents[2] / "conf"
# What a resuming command may change: the budget, what is evaluated, logged and saved and how often, the
# threads and the update's kernels (the same numbers within float rounding), and the remedies for a diverging
# run. The rest (env, networks, seed, selector, relabeling...) would make the checkpoint and the config
# disagree.
RESUMABLE = (
    "train.total_steps",
    "train.eval_every",
    "train.eval_episodes",
    "train.eval_envs",
    "train.log_every",
    "train.checkpoint_every",
    "train.checkpoint_replay",
    "train.progress",
    "train.timing",
    "train.objective",
    "agent.lr",
    "agent.grad_clip",
    "agent.fused_adam",
    "agent.compile",
    "agent.compile_mode",
    "torch_threads",
)
_ABSENT = "<not set>"


class RunFinished(Exception):
    """``resume=`` of a run that has made its ``train.total_steps``: nothing to do."""

    def __init__(self, message: str, summary: dict[str, float]) -> None:
        super().__init__(message)
        self.summary = summary


def setup_run(
    cfg: DictConfig, output_dir: Path, overrides: Sequence[str] | None = None, *, conf_dir: Path = CONF_DIR
) -> tuple[DictConfig, Path, Path | None]:
    """Returns ``(config, run directory, checkpoint to resume or None)`` and seeds everything.

    The run's console then shows torchrl's log records from WARNING up only (not its INFO line for every
    storage it initialises), unless torchrl's own ``RL_LOGGING_LEVEL`` environment variable is set.

    With ``resume=<run dir>`` the run continues in its own directory with the configuration stored in its
    checkpoint; the command's overrides of :data:`RESUMABLE` keys apply, any other override must agree with
    the run (see :func:`resume_config`). A fresh run refuses a directory that holds a checkpoint, except as
    a requeued SLURM job, which continues it. Every numeric setting is checked (:func:`validate_config`).

    Raises:
        ConfigError: a bad value, an override that cannot change on resume, a directory in use.
        RunFinished: ``resume=`` of a finished run (with its summary).
    """
    run_dir = Path(output_dir)
    if not cfg.get("resume") and requeued() and holds_checkpoint(run_dir):
        cfg.resume = str(run_dir)  # the same command again, after a preemption: continue
    resume_from = None
    if cfg.get("resume"):
        run_dir = Path(str(cfg.resume)).expanduser().resolve()
        resume_from = find_checkpoint(run_dir)
        if problem := run_dir_problem(run_dir, fresh=False):
            raise ConfigError(problem)
        # (find_checkpoint verified it; train() loads all of it)
        state = torch.load(resume_from / "state.pt", weights_only=False, map_location="cpu")
        cfg = resume_config(cfg, state, overrides or [], run_dir, conf_dir=conf_dir)
    else:
        if problem := run_dir_problem(run_dir, fresh=True):
            raise ConfigError(problem)
        validate_config(cfg)
        # fix the capacity in the config the checkpoints store, so a resume with more steps keeps it
        cfg.train.buffer_size = replay_capacity(cfg)
    if cfg.get("torch_threads"):
        torch.set_num_threads(int(cfg.torch_threads))
    _quiet_torchrl_info()
    random.seed(cfg.seed)
    np.random.seed(cfg.seed)
    torch.manual_seed(cfg.seed)
    if str(cfg.device).startswith("cuda") and not torch.cuda.is_available():
        raise ConfigError(f"device={cfg.device} but no CUDA device is visible: use device=cpu")
    return cfg, run_dir, resume_from


def _quiet_torchrl_info() -> None:
    # torchrl's logger has its own console handler (and does not propagate), at INFO unless RL_LOGGING_LEVEL
    # says otherwise: raise it for this run only where the user has not chosen a level. Set here, when a run
    # is configured, not on import, so that a pipeline of the user's own keeps torchrl's default.
    torchrl_logger = logging.getLogger("torchrl")
    if "RL_LOGGING_LEVEL" not in os.environ and torchrl_logger.getEffectiveLevel() < logging.WARNING:
        torchrl_logger.setLevel(logging.WARNING)


def resume_config(
    cfg: DictConfig,
    state: dict[str, Any],
    overrides: Sequence[str],
    run_dir: Path,
    *,
    conf_dir: Path = CONF_DIR,
) -> DictConfig:
    """The configuration a resumed run continues with: the checkpoint's, with the command's changes.

    ``cfg`` is what the resuming command composes. A ``key=value`` override of a :data:`RESUMABLE` key
    applies. Every other override must agree with the run, so that the original command may be repeated
    (a requeued job does): other ``key=value`` overrides must give the run's value, a group choice with a
    name (``env=``, ``agent=``, ``selector=``, ``density=``, ``logger=``) must be the run's, and one without
    (``ablation=``, ``+experiment=``) must change nothing that differs from the run. Anything else is refused
    in one line that lists each difference.
    """
    try:  # on today's schemas: settings added since the run was saved get their defaults
        saved = structure_config(state["config"])
    except ValueError as err:
        raise ConfigError(f"resume={run_dir}: the checkpoint's config: {err}") from None
    changes, refused = {}, []
    for key, new, explicit in _requested(cfg, overrides, conf_dir):
        old = _value(saved, key)
        if old == new or (key == "train.buffer_size" and new is None):  # null: the run's own capacity
            continue
        if explicit and key in RESUMABLE:
            changes[key] = new
        else:
            refused.append(f"{key}={_show(new)} (the run has {_show(old)})")
    if refused:
        raise ConfigError(
            f"resume={run_dir}: {', '.join(dict.fromkeys(refused))}: cannot change when resuming; "
            f"only {', '.join(RESUMABLE)} can"
        )
    for key, value in changes.items():
        OmegaConf.update(saved, key, value, force_add=True)
    if saved.train.buffer_size == whole_run_capacity(
        state["config"]
    ):  # a buffer that holds the whole run ...
        saved.train.buffer_size = max(whole_run_capacity(saved), saved.train.buffer_size)  # ... still does
    validate_config(saved)
    saved.resume = str(run_dir)

    progress = RunProgress()
    progress.load_state_dict(state["progress"])
    done, total = progress.env_steps, int(saved.train.total_steps)
    planned = int(state["config"]["train"]["total_steps"])  # the checkpoint's budget
    if done >= planned and total <= done:  # its final checkpoint, and no more steps asked for
        raise RunFinished(
            f"{run_dir} is finished: {done} env steps (train.total_steps={planned}), test success "
            f"{progress.last_test_success:.2f} (best {progress.best_test_success:.2f}); to train it longer: "
            f"python train.py resume={run_dir} train.total_steps=<more than {done}>",
            progress.summary(),
        )
    if total <= done:
        raise ConfigError(
            f"resume={run_dir}: train.total_steps={total}, but the run is at env step {done} already"
        )
    return saved


def apply_resume_changes(cfg: DictConfig, *, agent: GoalConditionedAgent, progress: RunProgress) -> None:
    """Applies what a resumed run's config may have changed to the restored state: the optimisers'
    learning rate (their state restores the old one) and the cadences' periods."""
    for optim in (agent.actor_optim, agent.critic_optim):
        for group in optim.param_groups:
            group["lr"] = float(cfg.agent.lr)
    progress.reschedule(cfg.train.eval_every, cfg.train.log_every, cfg.train.checkpoint_every)


def resume_episodes(train_env: TransformedEnv, writer: RFAABWriter, max_episode_steps: int) -> None:
    """Keeps a resumed run's episodes on the env steps of the run it continues.

    The training envs restart from a reset, but the episodes they were in the middle of are in the restored
    writer: each is ended where it stopped and held back (:meth:`RFAABWriter.end_pending_episodes`
    ``(hold=True)``), and each env's first episode is cut after the steps the interrupted one had left
    (:class:`~torchrl_mega.envs.TruncateFirstEpisodes`), where both are written. The buffer then grows, and
    optimisation starts, at the same env steps as in a run that never stopped (exactly so for episodes of
    ``max_episode_steps``; one that would have ended early by itself cannot be foreseen).

    Args:
        train_env: the training envs, before their collector starts them.
        writer: the replay's writer, as the checkpoint restored it.
        max_episode_steps: the envs' episode length.

    Example:
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl_mega.envs import BatchedPointMazeEnv
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(100), writer=RFAABWriter())
        >>> env = TransformedEnv(BatchedPointMazeEnv(2, max_episode_steps=5))
        >>> _ = rb.extend(env.rollout(3))  # stopped 3 steps into the 5-step episodes
        >>> resume_episodes(env, rb.writer, max_episode_steps=5)  # (the envs restart)
        >>> data = env.rollout(4, break_when_any_done=False)
        >>> data["next", "truncated"][0].flatten().tolist()  # the first episodes: the 2 steps left
        [False, True, False, False]
        >>> _ = rb.extend(data)
        >>> len(rb), rb.writer.pending_transitions  # 3 + 2 steps per env written, 2 more each running
        (10, 4)
    """
    steps = writer.pending_lengths
    writer.end_pending_episodes(hold=True)
    left = [max_episode_steps - n if 0 < n < max_episode_steps else 0 for n in steps]
    if any(left):
        train_env.insert_transform(0, TruncateFirstEpisodes(left))


def _requested(cfg: DictConfig, overrides: Sequence[str], conf_dir: Path) -> list[tuple[str, Any, bool]]:
    """``(key, the value the command composes, set by a key=value override?)`` for every key a command's
    overrides speak for (``resume=`` and Hydra's own settings aside): see :func:`resume_config`."""
    parsed = [(raw, OverridesParser.create().parse_override(raw)) for raw in overrides]
    parsed = [(raw, o) for raw, o in parsed if not o.is_hydra_override() and o.key_or_group != "resume"]
    explicit = {o.key_or_group for _, o in parsed if not (conf_dir / o.key_or_group).is_dir()}
    requested = [(key, _value(cfg, key), True) for key in sorted(explicit)]
    for raw, override in parsed:
        group = override.key_or_group
        if group in explicit:
            continue
        names = [k for k in (f"{group}.name", f"{group}.backend") if _value(cfg, k) != _ABSENT]
        if names:  # the group's own name says which option the run used
            requested.append((names[0], _value(cfg, names[0]), False))
            continue
        # a global preset: what it changes in this command, the other overrides alike
        without = _leaves(compose_config(*(o for o in overrides if o != raw), conf_dir=conf_dir))
        for key, value in _leaves(cfg).items():
            if without.get(key, _ABSENT) != value and not any(
                key == e or key.startswith(f"{e}.") for e in explicit
            ):
                requested.append((key, value, False))
    return requested


def compose_config(*overrides: str, conf_dir: str | Path = CONF_DIR) -> DictConfig:
    """The run config ``python train.py <overrides>`` would get, composed by Hydra from ``conf/`` on the
    schemas of :mod:`torchrl_mega.config` (for notebooks, scripts and tests; inside a running Hydra app it
    composes with that app's search path).

    Example:
        >>> cfg = compose_config("env=pointmaze", "selector=omega")
        >>> cfg.selector.bias, cfg.env.terminate_on_success, cfg.train.total_steps
        (-3.0, True, 2500000)
    """
    if GlobalHydra.instance().is_initialized():  # inside train.py's Hydra app (or a test's compose)
        return compose("config", overrides=list(overrides))
    with initialize_config_dir(config_dir=str(Path(conf_dir).resolve()), version_base="1.3"):
        return compose("config", overrides=list(overrides))


def _leaves(cfg: DictConfig) -> dict[str, Any]:
    """``dotted key -> value`` of every leaf (lists are leaves), interpolations resolved."""
    out: dict[str, Any] = {}

    def walk(node: Any, prefix: str) -> None:
        if isinstance(node, dict) and node:
            for k, v in node.items():
                walk(v, f"{prefix}{k}.")
        else:
            out[prefix[:-1]] = node

    walk(OmegaConf.to_container(cfg, resolve=True), "")
    return out


def _value(cfg: DictConfig, key: str) -> Any:
    value = OmegaConf.select(cfg, key, default=_ABSENT)
    return OmegaConf.to_container(value, resolve=True) if OmegaConf.is_config(value) else value


def _show(value: Any) -> str:
    return value if value == _ABSENT else repr(value) if isinstance(value, str) else str(value)
