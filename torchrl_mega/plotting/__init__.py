"""Figures for MEGA experiments (matplotlib, Agg-safe: no pyplot state, no ``plt.show``).

``python -m torchrl_mega.plotting curves|coverage ...`` draws them from run directories. Learning curves
come in three steps: :mod:`.runs` (finding and reading run directories), :mod:`.statistics` (seed mean and
std on a common env-step grid) and :mod:`.curves` (the figure).
"""

from torchrl_mega.plotting.coverage import achieved_goals, cells_reached_curve, plot_coverage
from torchrl_mega.plotting.curves import plot_curves
from torchrl_mega.plotting.maze import plot_pointmaze
from torchrl_mega.plotting.runs import find_runs, group_runs, load_runs
from torchrl_mega.plotting.statistics import compute_curves

__all__ = [
    "achieved_goals",
    "cells_reached_curve",
    "compute_curves",
    "find_runs",
    "group_runs",
    "load_runs",
    "plot_coverage",
    "plot_curves",
    "plot_pointmaze",
]
