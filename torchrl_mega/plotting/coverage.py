"""PointMaze coverage from a run's replay buffer: achieved goals up to chosen env steps (the paper's
Figure 10 style, one maze panel per step) and the number of maze cells reached over time.

A run's checkpoint (``<run>/checkpoint/replay/storage``, a memmapped TensorDict) holds every transition of
the run. The episode writer stores each episode when it ends, tagged with a global ``episode`` id, so
sorting the slots by ``(episode, episode_step)`` gives the order episodes finished in: the ``k``-th
transition in that order is, to within one episode per parallel env, env step ``k`` (an episode still
running when the checkpoint was written is not in it). Eval episodes are never stored.

Example:
    >>> import tempfile
    >>> from torchrl_mega.plotting.coverage import cells_reached_curve, plot_coverage
    >>> steps, cells = cells_reached_curve(run_dir, every=100)
    >>> plot_coverage(run_dir, [100, 200, 300]).savefig(Path(tempfile.mkdtemp()) / "coverage.png")
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

from torchrl_mega.envs.pointmaze import MAZE_SIZE, cell_of
from torchrl_mega.plotting.curves import PlotInputError, config_get, format_steps
from torchrl_mega.plotting.maze import plot_pointmaze
from torchrl_mega.plotting.runs import load_config

__all__ = [
    "ReplayGoals",
    "achieved_goals",
    "cells_reached_by_step",
    "cells_reached_curve",
    "load_replay_goals",
    "plot_coverage",
]

NUM_CELLS = MAZE_SIZE * MAZE_SIZE


@dataclass
class ReplayGoals:
    """A run's stored transitions in env-step order.

    ``achieved``: ``[N, 2]`` achieved goal after each step (``("next", "achieved_goal")``); ``start``:
    ``[N, 2]`` the achieved goal before it; ``episode``: ``[N]`` episode ids (None for a storage without
    them, whose slot order is then taken as env-step order).
    """

    achieved: np.ndarray
    start: np.ndarray
    episode: np.ndarray | None

    def __len__(self) -> int:
        return int(self.achieved.shape[0])


def _storage_dir(run_dir: Path) -> Path:
    from torchrl_mega.training.checkpoint import MissingCheckpointError, find_checkpoint

    try:
        checkpoint = find_checkpoint(run_dir)
    except MissingCheckpointError:
        raise PlotInputError(
            f"{run_dir}: no complete checkpoint in it (train.py writes one every "
            "train.checkpoint_every env steps and at the end of a run)"
        ) from None
    storage = checkpoint / "replay" / "storage"
    if not (storage / "storage_metadata.json").is_file():
        raise PlotInputError(f"{checkpoint}: no replay buffer in it (run with train.checkpoint_replay=true)")
    return storage


def _check_pointmaze(run_dir: Path) -> None:
    if not (run_dir / ".hydra" / "config.yaml").is_file():
        return  # a bare checkpoint: the goal dimension check below still applies
    env = config_get(load_config(run_dir), "env.name", None)
    if env is not None and env != "pointmaze":
        raise PlotInputError(
            f"{run_dir}: coverage plots are for env=pointmaze runs, this one has env.name={env}"
        )


def load_replay_goals(run_dir: str | Path) -> ReplayGoals:
    """Reads the achieved goals of a PointMaze run's checkpointed replay buffer, in env-step order.

    Args:
        run_dir: the run directory (its newest complete checkpoint is read, see ``find_checkpoint``).

    Returns:
        The goals.

    Raises:
        PlotInputError: no checkpoint or replay in it, not a PointMaze run, or a buffer that overwrote its
            oldest episodes (``train.buffer_size`` below the run's length: the early steps are gone).

    Example:
        >>> goals = load_replay_goals(run_dir)  # a run of 300 env steps
        >>> len(goals), goals.achieved.shape
        (300, (300, 2))
    """
    from tensordict import TensorDict

    run_dir = Path(run_dir).expanduser()
    if not run_dir.is_dir():
        raise PlotInputError(f"{run_dir}: no such run directory")
    _check_pointmaze(run_dir)
    storage = _storage_dir(run_dir)
    n = int(json.loads((storage / "storage_metadata.json").read_text())["len"])
    td = TensorDict.load_memmap(storage)
    achieved = td["next", "achieved_goal"][:n].numpy().astype(np.float64)
    if achieved.ndim != 2 or achieved.shape[-1] != 2:
        raise PlotInputError(
            f"{run_dir}: achieved goals of shape {tuple(achieved.shape)}, not PointMaze's [N, 2]"
        )
    start = td["achieved_goal"][:n].numpy().astype(np.float64)
    keys = td.keys()
    if "episode" not in keys or "episode_step" not in keys:
        return ReplayGoals(achieved, start, None)
    episode = td["episode"][:n].numpy().reshape(-1).astype(np.int64)
    step = td["episode_step"][:n].numpy().reshape(-1).astype(np.int64)
    if n and "episode_steps_left" in keys:
        # Every episode 0..E-1 must be whole, else the buffer wrapped and the earliest steps are lost.
        length = step + td["episode_steps_left"][:n].numpy().reshape(-1).astype(np.int64) + 1
        counts = np.bincount(episode)
        if episode.min() != 0 or (counts == 0).any() or (counts[episode] != length).any():
            raise PlotInputError(
                f"{run_dir}: its replay buffer overwrote its oldest episodes (train.buffer_size is smaller "
                "than the run), so coverage by env step is unknown"
            )
    order = np.lexsort((step, episode))
    return ReplayGoals(achieved[order], start[order], episode[order])


def achieved_goals(run_dir: str | Path) -> np.ndarray:
    """``[N, 2]`` achieved goals of a PointMaze run's replay buffer, in env-step order.

    Example:
        >>> achieved_goals(run_dir).shape
        (300, 2)
    """
    return load_replay_goals(run_dir).achieved


def cells_reached_by_step(goals: np.ndarray, steps: Sequence[int]) -> np.ndarray:
    """Number of the 100 maze cells reached by ``goals[:s]`` for each ``s`` in ``steps``.

    Args:
        goals: ``[N, 2]`` achieved goals in env-step order.
        steps: step counts (values above ``N`` count all goals).

    Example:
        >>> g = np.array([[0.0, 0.0], [0.1, 0.0], [1.0, 0.0], [1.0, 1.0]])
        >>> cells_reached_by_step(g, [1, 2, 3, 4]).tolist()
        [1, 1, 2, 3]
    """
    cells = np.asarray(cell_of(np.asarray(goals, dtype=np.float64)), dtype=np.int64).reshape(-1)
    first = np.full(NUM_CELLS, np.iinfo(np.int64).max)
    np.minimum.at(first, cells, np.arange(cells.size))  # first step index reaching each cell
    return np.array([int((first < int(s)).sum()) for s in steps], dtype=np.int64)


def cells_reached_curve(run_dir: str | Path, every: int) -> tuple[np.ndarray, np.ndarray]:
    """Maze cells reached by a run's achieved goals after every ``every`` env steps (and at the end).

    Args:
        run_dir: a PointMaze run directory with a checkpointed replay buffer.
        every: spacing in env steps.

    Returns:
        ``(steps, cells)``: int64 arrays; ``steps`` are ``every, 2 * every, ...`` up to the number of
        stored transitions, which is the last step.

    Example:
        >>> steps, cells = cells_reached_curve(run_dir, 120)  # 300 stored transitions
        >>> steps.tolist()
        [120, 240, 300]
    """
    if every <= 0:
        raise ValueError(f"every must be positive, not {every}")
    goals = achieved_goals(run_dir)
    n = goals.shape[0]
    steps = list(range(every, n + 1, every))
    if not steps or steps[-1] != n:
        steps.append(n)
    return np.asarray(steps, dtype=np.int64), cells_reached_by_step(goals, steps)


def _last_episodes(goals: ReplayGoals, upto: int, count: int) -> list[np.ndarray]:
    """Achieved-goal paths of the last ``count`` episodes that ended within the first ``upto`` steps."""
    if count <= 0 or goals.episode is None or upto == 0:
        return []
    ep = goals.episode[:upto]
    starts = np.flatnonzero(np.r_[True, ep[1:] != ep[:-1]])
    ends = np.r_[starts[1:], upto]
    if upto < len(goals) and goals.episode[upto] == ep[-1]:  # the last one is cut at `upto`
        starts, ends = starts[:-1], ends[:-1]
    return [
        np.concatenate([goals.start[s : s + 1], goals.achieved[s:e]])
        for s, e in zip(starts[-count:], ends[-count:], strict=True)
    ]


def plot_coverage(
    run_dir: str | Path,
    steps: Sequence[int] | None = None,
    *,
    trajectories: int = 0,
    max_points: int = 20_000,
    panel_size: float = 3.4,
    point_size: float = 2.0,
    title: str | None = None,
    seed: int = 0,
) -> Figure:
    """One maze panel per step: every achieved goal of the run's first ``s`` env steps.

    Args:
        run_dir: a PointMaze run directory with a checkpointed replay buffer.
        steps: env steps to draw at (increasing or not); default: a quarter, half, three quarters and all
            of the stored transitions.
        trajectories: also draw the achieved-goal paths of the last this many episodes finished by each
            step (as the paper's Figure 10 does).
        max_points: draw at most this many goals per panel (a uniform subsample; cells counts use all).
        panel_size: panel width and height in inches.
        point_size: scatter marker size.
        title: figure title; default: the run's selector, env and seed from its config.
        seed: subsampling seed.

    Returns:
        A matplotlib ``Figure`` whose panel titles give the step and the number of cells reached.

    Raises:
        PlotInputError: see :func:`load_replay_goals`, or a step beyond the stored transitions.

    Example:
        >>> import tempfile
        >>> fig = plot_coverage(run_dir, [100, 300], trajectories=2)
        >>> [ax.get_title() for ax in fig.axes]
        ['100 env steps\\n8 / 100 cells', '300 env steps\\n18 / 100 cells']
        >>> fig.savefig(Path(tempfile.mkdtemp()) / "coverage.png")
    """
    run_dir = Path(run_dir).expanduser()
    goals = load_replay_goals(run_dir)
    n = len(goals)
    if n == 0:
        raise PlotInputError(f"{run_dir}: its replay buffer is empty")
    if steps is None:
        steps = sorted({max(1, round(n * q)) for q in (0.25, 0.5, 0.75, 1.0)})
    steps = [int(s) for s in steps]
    if not steps:
        raise PlotInputError("no steps to draw")
    for s in steps:
        if not 0 < s <= n:
            raise PlotInputError(
                f"step {s:,} is outside 1..{n:,} (the transitions in {run_dir}'s replay buffer)"
            )
    cells = cells_reached_by_step(goals.achieved, steps)
    rng = np.random.default_rng(seed)
    fig = Figure(figsize=(panel_size * len(steps), panel_size + 0.7), layout="constrained")
    axes = fig.subplots(1, len(steps), squeeze=False)[0]
    for ax, s, c in zip(axes, steps, cells, strict=True):
        shown = goals.achieved[:s]
        if s > max_points:
            shown = shown[np.sort(rng.choice(s, size=max_points, replace=False))]
        plot_pointmaze(
            ax=ax,
            points=shown,
            trajectories=_last_episodes(goals, s, trajectories) or None,
            title=f"{format_steps(s)} env steps\n{c} / {NUM_CELLS} cells",
            point_size=point_size,
            point_alpha=0.5,
        )
    if title is None and (run_dir / ".hydra" / "config.yaml").is_file():
        config = load_config(run_dir)
        parts = [config_get(config, k, None) for k in ("selector.name", "env.name")]
        seed_value = config_get(config, "seed", None)
        title = " on ".join(str(p) for p in parts if p is not None)
        if seed_value is not None:
            title += f", seed {seed_value}"
        title += ": achieved goals"
    if title:
        fig.suptitle(title)
    return fig
