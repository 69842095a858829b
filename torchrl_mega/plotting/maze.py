"""PointMaze figures: walls, achieved-goal scatters and trajectories (as in the paper's coverage plots).

Only the object-oriented matplotlib API is used (a bare :class:`matplotlib.figure.Figure` when no axes are
given), so it works under the Agg backend, in threads and without a display; nothing calls ``plt.show``.

Example:
    >>> import tempfile
    >>> from pathlib import Path
    >>> import numpy as np
    >>> from torchrl_mega.plotting.maze import plot_pointmaze
    >>> ax = plot_pointmaze(points=np.random.default_rng(0).uniform(-0.5, 9.5, (100, 2)), title="coverage")
    >>> ax.figure.savefig(Path(tempfile.mkdtemp()) / "pointmaze_example.png")
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle

from torchrl_mega.envs.pointmaze import GOAL_REGION, HIGH, LOW, START_REGION, wall_segments

__all__ = ["plot_pointmaze"]


def _to_numpy(x: Any) -> np.ndarray:
    if type(x).__module__.startswith("torch"):
        x = x.detach().cpu().numpy()
    return np.asarray(x, dtype=np.float64)


def plot_pointmaze(
    ax: Axes | None = None,
    points: Any = None,
    trajectories: Any = None,
    goal: Any = None,
    title: str | None = None,
    *,
    values: Any = None,
    cmap: str = "viridis",
    point_size: float = 4.0,
    point_alpha: float = 0.6,
    point_color: str = "tab:blue",
    trajectory_color: Any = "tab:orange",
    trajectory_width: float = 1.0,
    trajectory_alpha: float = 0.8,
    wall_color: str = "black",
    wall_width: float = 2.0,
    show_regions: bool = True,
    colorbar: bool = False,
    figsize: tuple[float, float] = (4.0, 4.0),
    **kwargs: Any,
) -> Axes:
    """Draw the PointMaze walls, optionally with points, trajectories and goals.

    Args:
        ax: axes to draw on; a new ``Figure`` (not registered with pyplot) is made when None.
        points: ``[..., 2]`` positions to scatter (NumPy or torch), e.g. achieved goals.
        trajectories: ``[B, T, 2]`` array or a sequence of ``[T_i, 2]`` arrays drawn as polylines.
        goal: one ``(x, y)`` or ``[M, 2]`` goals, drawn as red stars.
        title: axes title.
        values: optional ``[...]`` colour values for ``points`` (uses ``cmap``), e.g. density or time.
        cmap: colormap for ``values``.
        point_size: scatter marker size.
        point_alpha: scatter alpha.
        point_color: scatter colour when ``values`` is None.
        trajectory_color: one colour for all trajectories, or one per trajectory.
        trajectory_width: polyline width.
        trajectory_alpha: polyline alpha.
        wall_color: wall colour.
        wall_width: wall line width (points).
        show_regions: shade the start region (green) and the desired-goal region (red), the reference's
            (``START_REGION``, ``GOAL_REGION``: the env's defaults).
        colorbar: add a colour bar for ``values``.
        figsize: size of the new figure when ``ax`` is None.
        **kwargs: passed on to ``ax.scatter`` for the points.

    Returns:
        The axes drawn on (``ax.figure`` is its figure).

    Example:
        >>> import numpy as np
        >>> traj = np.cumsum(np.full((20, 2), 0.2), axis=0)
        >>> ax = plot_pointmaze(trajectories=[traj], goal=(9.0, 9.0))
        >>> len(ax.collections) >= 2
        True
    """
    if ax is None:
        ax = Figure(figsize=figsize).add_subplot()

    if show_regions:
        for (low, high), colour in ((START_REGION, "tab:green"), (GOAL_REGION, "red")):
            width, height = high - low
            ax.add_patch(Rectangle(tuple(low), width, height, color=colour, alpha=0.15, lw=0))

    ax.add_collection(
        LineCollection(
            wall_segments(), colors=wall_color, linewidths=wall_width, capstyle="projecting", zorder=3
        )
    )

    if trajectories is not None:
        if isinstance(trajectories, Sequence) and not isinstance(trajectories, np.ndarray):
            lines = [_to_numpy(t).reshape(-1, 2) for t in trajectories]
        else:
            arr = _to_numpy(trajectories)
            lines = list(arr.reshape(-1, arr.shape[-2], 2)) if arr.ndim >= 3 else [arr.reshape(-1, 2)]
        if lines:
            ax.add_collection(
                LineCollection(
                    lines,
                    colors=trajectory_color,
                    linewidths=trajectory_width,
                    alpha=trajectory_alpha,
                    zorder=2,
                )
            )

    if points is not None:
        pts = _to_numpy(points).reshape(-1, 2)
        scatter_kw: dict[str, Any] = {"s": point_size, "alpha": point_alpha, "linewidths": 0, "zorder": 1}
        if values is not None:
            scatter_kw.update(c=_to_numpy(values).reshape(-1), cmap=cmap)
        else:
            scatter_kw.update(color=point_color)
        scatter_kw.update(kwargs)
        sc = ax.scatter(pts[:, 0], pts[:, 1], **scatter_kw)
        if colorbar and values is not None:
            ax.figure.colorbar(sc, ax=ax)

    if goal is not None:
        g = _to_numpy(goal).reshape(-1, 2)
        ax.scatter(
            g[:, 0], g[:, 1], marker="*", s=80, color="red", edgecolors="black", linewidths=0.5, zorder=4
        )

    pad = 0.2
    ax.set_xlim(LOW - pad, HIGH + pad)
    ax.set_ylim(LOW - pad, HIGH + pad)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    for spine in ax.spines.values():  # the outer walls are the frame
        spine.set_visible(False)
    if title is not None:
        ax.set_title(title)
    return ax
