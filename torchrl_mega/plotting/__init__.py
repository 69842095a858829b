"""Figures for MEGA experiments (matplotlib, Agg-safe: no pyplot state, no ``plt.show``)."""

from torchrl_mega.plotting.maze import plot_pointmaze

__all__ = ["plot_pointmaze"]
