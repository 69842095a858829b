"""Learning curves of ``train.py`` runs: mean ± 1 std across seeds against environment steps.

The work is split by concern: :mod:`~torchrl_mega.plotting.runs` finds run directories and reads their
configs and CSV logs, :mod:`~torchrl_mega.plotting.statistics` aligns each group's seeds on a common
env-step grid and takes mean and std, and this module draws the result, one panel per metric with a shaded
±1 standard deviation band, as in the paper's figures (which follow Plappert et al., 2018). The names of
the other two modules are importable from here as well.

Only matplotlib's object-oriented API is used (no pyplot state), so figures can be made under Agg, in
threads and without a display.

Example:
    >>> import tempfile
    >>> from torchrl_mega.plotting.curves import compute_curves, load_runs, plot_curves
    >>> runs = load_runs([sweep])
    >>> curves, skipped = compute_curves(runs, ["selector.name"])
    >>> plot_curves(curves).savefig(Path(tempfile.mkdtemp()) / "curves.png")
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FuncFormatter

from torchrl_mega.plotting.runs import (
    PlotInputError,
    Run,
    Series,
    config_get,
    find_runs,
    group_label,
    group_runs,
    load_run,
    load_runs,
    read_scalars,
    tidy_table,
    write_csv,
)
from torchrl_mega.plotting.statistics import (
    DEFAULT_METRICS,
    AlignMode,
    Curve,
    aggregate,
    align,
    compute_curves,
    curves_table,
    mean_std,
    smooth,
)

__all__ = [
    "DEFAULT_METRICS",
    "METRIC_LABELS",
    "AlignMode",
    "Curve",
    "PlotInputError",
    "Run",
    "Series",
    "aggregate",
    "align",
    "compute_curves",
    "config_get",
    "curves_table",
    "find_runs",
    "format_steps",
    "group_label",
    "group_runs",
    "load_run",
    "load_runs",
    "mean_std",
    "plot_curves",
    "read_scalars",
    "save_figure",
    "smooth",
    "tidy_table",
    "write_csv",
]

#: Axis labels for the metrics ``train.py`` logs; any other metric is labelled by its name.
METRIC_LABELS: dict[str, str] = {
    "test_success": "Test success rate",
    "train_success": "Train success rate",
    "intrinsic_success": "Intrinsic success rate",
    "intrinsic_success_last10": "Intrinsic success (last 10 episodes)",
    "ag_entropy": "Achieved-goal entropy",
    "cells_reached": "Maze cells reached",
    "cell_entropy": "Achieved-goal entropy over the cells (nats)",
    "omega_alpha": "OMEGA α",
    "omega_kl": "KL(p_dg || p_ag)",
    "cutoff": "Q cutoff",
    "loss_critic": "Critic loss",
    "loss_actor": "Actor loss",
    "env_steps_per_s": "Env steps / s",
    "buffer_size": "Replay buffer size",
}


def format_steps(x: float, _pos: Any = None) -> str:
    """Env-step tick label: ``0``, ``500``, ``50k``, ``1.5M``.

    Example:
        >>> [format_steps(v) for v in (0, 500, 50_000, 1_500_000)]
        ['0', '500', '50k', '1.5M']
    """
    for scale, suffix in ((1e6, "M"), (1e3, "k")):
        if abs(x) >= scale:
            return f"{x / scale:.3g}{suffix}"
    return f"{x:.3g}"


def _is_rate(metric: str) -> bool:
    return "success" in metric or metric == "omega_alpha"


def plot_curves(
    curves: Mapping[str, Sequence[Curve]],
    *,
    ncols: int = 4,
    panel_size: tuple[float, float] = (4.0, 3.0),
    title: str | None = None,
    legend_title: str | None = None,
    band_alpha: float = 0.25,
) -> Figure:
    """One panel per metric: each group's mean (line) and ±1 std (shaded band) against env steps.

    Groups keep one colour across panels; one legend (with each group's number of runs) sits under the
    panels. Success rates and OMEGA's α get a ``[0, 1]`` y-axis.

    Args:
        curves: ``metric -> curves`` from :func:`compute_curves`.
        ncols: panels per row.
        panel_size: ``(width, height)`` of one panel in inches.
        title: figure title.
        legend_title: legend title, e.g. the grouping key.
        band_alpha: opacity of the std bands.

    Returns:
        A matplotlib ``Figure`` (not registered with pyplot).

    Example:
        >>> import numpy as np
        >>> c = Curve("test_success", "mega", ("mega",), np.array([0, 100]), np.array([0.1, 0.5]),
        ...           np.array([0.05, 0.1]), np.array([2, 2]), np.zeros((2, 2)), [])
        >>> fig = plot_curves({"test_success": [c]})
        >>> fig.axes[0].get_xlabel()
        'Environment steps'
    """
    metrics = [m for m, cs in curves.items() if cs]
    if not metrics:
        raise ValueError("plot_curves needs at least one metric with a curve")
    ncols = max(1, min(ncols, len(metrics)))
    nrows = math.ceil(len(metrics) / ncols)
    fig = Figure(figsize=(panel_size[0] * ncols, panel_size[1] * nrows + 0.6), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    colours: dict[str, str] = {}
    sizes: dict[str, int] = {}
    for metric in metrics:
        for curve in curves[metric]:
            colours.setdefault(curve.label, f"C{len(colours) % 10}")
            sizes[curve.label] = max(sizes.get(curve.label, 0), len(curve.runs))
    for ax, metric in zip(axes, metrics, strict=False):
        for curve in curves[metric]:
            colour = colours[curve.label]
            single = curve.steps.size == 1
            ax.plot(curve.steps, curve.mean, color=colour, lw=1.8, marker="o" if single else None)
            if single:
                ax.errorbar(curve.steps, curve.mean, yerr=curve.std, color=colour, capsize=3)
            else:
                ax.fill_between(
                    curve.steps,
                    curve.mean - curve.std,
                    curve.mean + curve.std,
                    color=colour,
                    alpha=band_alpha,
                    linewidth=0,
                )
        ax.set_xlabel("Environment steps")
        ax.set_ylabel(METRIC_LABELS.get(metric, metric))
        ax.xaxis.set_major_formatter(FuncFormatter(format_steps))
        ax.set_xlim(left=0)
        if _is_rate(metric):
            ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3, lw=0.6)
        for side in ("top", "right"):
            ax.spines[side].set_visible(False)
    for ax in axes[len(metrics) :]:
        ax.set_visible(False)
    handles = [Line2D([], [], color=c, lw=2.5) for c in colours.values()]
    labels = [f"{label} ({sizes[label]} run{'s' * (sizes[label] != 1)})" for label in colours]
    fig.legend(
        handles,
        labels,
        loc="outside lower center",
        ncols=min(len(labels), 5),
        frameon=False,
        title=legend_title,
    )
    if title:
        fig.suptitle(title)
    return fig


def save_figure(fig: Figure, path: str | Path, dpi: int = 150) -> Path:
    """Saves ``fig`` (format from the suffix: png, pdf, svg, ...), creating parent folders.

    Example:
        >>> import tempfile
        >>> save_figure(Figure(), Path(tempfile.mkdtemp()) / "empty_figure.png").name
        'empty_figure.png'
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path
