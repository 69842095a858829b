"""Figures for MEGA experiments (matplotlib, Agg-safe: no pyplot state, no ``plt.show``).

``python -m torchrl_mega.plotting curves|coverage ...`` draws them from run directories.
"""

from torchrl_mega.plotting.coverage import achieved_goals, cells_reached_curve, plot_coverage
from torchrl_mega.plotting.curves import compute_curves, find_runs, group_runs, load_runs, plot_curves
from torchrl_mega.plotting.maze import plot_pointmaze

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
