"""Everything ``train.py`` is made of: factories, schedule, evaluation, checkpoints, bookkeeping."""

from torchrl_mega.training.checkpoint import (
    MissingCheckpointError,
    find_checkpoint,
    load_checkpoint,
    restore_training_state,
    save_checkpoint,
    training_state,
)
from torchrl_mega.training.evaluation import evaluate
from torchrl_mega.training.factories import (
    ConfigError,
    make_agent,
    make_collector,
    make_env,
    make_eval_env,
    make_logger,
    make_relabeler,
    make_replay,
    make_reward_fn,
    make_selector,
    make_timer,
    make_train_env,
    validate_config,
)
from torchrl_mega.training.guard import (
    NonFiniteError,
    RunGuard,
    RunStopped,
    check_finite,
    divergence_advice,
    finite_actions,
)
from torchrl_mega.training.metrics import CellsReached, desired_goal_coverage, exploration_metrics
from torchrl_mega.training.progress import (
    Cadence,
    EpisodeStats,
    MetricMeans,
    RunProgress,
    truncate_scalar_logs,
    write_summary,
)
from torchrl_mega.training.schedule import OptimizationSchedule
from torchrl_mega.training.setup import (
    RESUMABLE,
    RunFinished,
    apply_resume_changes,
    compose_config,
    resume_episodes,
    setup_run,
)
from torchrl_mega.training.timing import PhaseTimer

__all__ = [
    "RESUMABLE",
    "Cadence",
    "CellsReached",
    "ConfigError",
    "EpisodeStats",
    "MetricMeans",
    "MissingCheckpointError",
    "NonFiniteError",
    "OptimizationSchedule",
    "PhaseTimer",
    "RunFinished",
    "RunGuard",
    "RunProgress",
    "RunStopped",
    "apply_resume_changes",
    "check_finite",
    "compose_config",
    "desired_goal_coverage",
    "divergence_advice",
    "evaluate",
    "exploration_metrics",
    "find_checkpoint",
    "finite_actions",
    "load_checkpoint",
    "make_agent",
    "make_collector",
    "make_env",
    "make_eval_env",
    "make_logger",
    "make_relabeler",
    "make_replay",
    "make_reward_fn",
    "make_selector",
    "make_timer",
    "make_train_env",
    "restore_training_state",
    "resume_episodes",
    "save_checkpoint",
    "setup_run",
    "training_state",
    "truncate_scalar_logs",
    "validate_config",
    "write_summary",
]
