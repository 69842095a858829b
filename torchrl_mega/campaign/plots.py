"""A campaign's figures, drawn from its results folder alone (a clone of the repository suffices).

One figure per entry of the campaign file's ``figures``: one panel per metric, one line per method: the
mean over the seeds whose results exist, with a +-1 std band (the paper's style), against env steps or
wall-clock hours. A method is drawn from its finished seeds, and its legend names the unfinished ones left
out (a mean over seeds that stop at different steps would change meaning along the curve); a method with no
finished seed yet is drawn dashed from its unfinished ones.
"""

from __future__ import annotations

import contextlib
import math
import textwrap
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure as MplFigure

from torchrl_mega.campaign.spec import Campaign, CampaignError, Figure
from torchrl_mega.plotting.curves import METRIC_LABELS, format_steps, save_figure
from torchrl_mega.plotting.runs import PlotInputError, Run, Series, load_run
from torchrl_mega.plotting.statistics import aggregate
from torchrl_mega.training.progress import SUMMARY_FILE

__all__ = ["draw_figure", "plot_campaign", "wall_clock_hours"]

LABELS = {**METRIC_LABELS, "cells_reached": "Maze cells reached (of 100)"}


def wall_clock_hours(run: Run) -> Series | None:
    """Hours of training at each logged step, from the logged speeds (``env_steps_per_s``, the speed
    over the steps since the previous log row)."""
    speed = run.scalars.get("env_steps_per_s")
    if speed is None or len(speed) == 0:
        return None
    steps = speed.steps.astype(np.float64)
    seconds = np.cumsum(np.diff(np.r_[0.0, steps]) / np.maximum(speed.values, 1e-9))
    return Series(speed.steps, seconds / 3600.0)


def _against_hours(run: Run, metric: str) -> Series | None:
    hours, series = wall_clock_hours(run), run.scalars.get(metric)
    if hours is None or series is None or len(series) == 0:
        return None
    t = np.interp(series.steps, np.r_[0, hours.steps], np.r_[0.0, hours.values])
    # a grid of minutes, so that seeds align (statistics take the steps all seeds share)
    grid = np.arange(0.0, t[-1] + 1e-12, 1 / 60.0)
    return Series((grid * 60).round().astype(np.int64), np.interp(grid, t, series.values))


def method_runs(campaign: Campaign, results_dir: Path, method: str) -> tuple[list[Run], list[Run]]:
    """``(finished, unfinished)`` runs of ``method`` that have results."""
    finished, unfinished = [], []
    for spec in campaign.runs:
        path = results_dir / spec.name
        if spec.method.name != method or not (path / ".hydra" / "config.yaml").is_file():
            continue
        run = load_run(path)
        if not run.scalars:
            continue
        (finished if (path / SUMMARY_FILE).is_file() else unfinished).append(run)
    return finished, unfinished


def no_results(campaign: Campaign, results_dir: Path) -> CampaignError:
    """The error of a figure or table asked for before any run of ``campaign`` has results."""
    return CampaignError(f"{results_dir}: no results of campaign {campaign.name}'s runs yet")


def last_step(run: Run) -> int:
    """The newest env step a run logged."""
    return max((int(s.steps[-1]) for s in run.scalars.values() if len(s)), default=0)


def draw_figure(campaign: Campaign, figure: Figure, results_dir: str | Path) -> MplFigure | None:
    """The figure, or ``None`` when none of its methods has results yet."""
    results_dir = Path(results_dir)
    ncols = min(len(figure.metrics), 3)
    nrows = math.ceil(len(figure.metrics) / ncols)
    # one legend column per panel column (long labels: wider would be cut off), and height for its rows
    legend_rows = math.ceil(len(figure.methods) / ncols)
    fig = MplFigure(figsize=(4.6 * ncols, 3.4 * nrows + 0.5 + 0.22 * legend_rows), layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    handles, labels = {}, {}
    for i, name in enumerate(figure.methods):
        method = campaign.methods[name]
        finished, unfinished = method_runs(campaign, results_dir, name)
        runs = finished or unfinished
        if not runs:
            continue
        colour = f"C{i % 10}"
        dashed = not finished
        for ax, metric in zip(axes, figure.metrics, strict=False):
            if figure.x == "wall_clock":
                shown = []
                for run in runs:
                    series = _against_hours(run, metric)
                    if series is not None:
                        shown.append(Run(run.path, run.config, {metric: series}))
            else:
                shown = runs
            curve = aggregate(shown, metric, how="union", label=method.label)
            if curve is None:
                continue
            x = curve.steps / 60.0 if figure.x == "wall_clock" else curve.steps
            (line,) = ax.plot(x, curve.mean, color=colour, lw=1.8, ls="--" if dashed else "-")
            if x.size > 1:
                ax.fill_between(
                    x, curve.mean - curve.std, curve.mean + curve.std, color=colour, alpha=0.2, lw=0
                )
            handles[name] = line
        seeds = f"{len(runs)} seed{'s' * (len(runs) != 1)}"
        if unfinished:
            at = ", ".join(f"{Path(r.path).name} at {format_steps(last_step(r))}" for r in unfinished)
            seeds += f"; unfinished: {at}" if dashed else f"; not drawn, unfinished: {at}"
        # (wrapped to a panel's width: a legend column may not be wider than its panel)
        labels[name] = textwrap.fill(f"{method.label} ({seeds})", width=int(13 * 4.6))
    if not handles:
        return None
    for ax, metric in zip(axes, figure.metrics, strict=False):
        ax.set_xlabel("Wall-clock hours" if figure.x == "wall_clock" else "Environment steps")
        if figure.x != "wall_clock":
            from matplotlib.ticker import FuncFormatter

            ax.xaxis.set_major_formatter(FuncFormatter(format_steps))
        ax.set_ylabel(LABELS.get(metric, metric))
        ax.set_xlim(left=0)
        if "success" in metric or metric == "omega_alpha":
            ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3, lw=0.6)
        for side in ("top", "right"):
            ax.spines[side].set_visible(False)
    for ax in axes[len(figure.metrics) :]:
        ax.set_visible(False)
    fig.legend(
        list(handles.values()),
        [labels[n] for n in handles],
        loc="outside lower center",
        ncols=min(len(handles), ncols),
        frameon=False,
        fontsize="small",
    )
    # (wrapped to the panels' width: a one-panel figure would cut a long title off at both sides)
    fig.suptitle(textwrap.fill(figure.title, width=int(10 * 4.6 * ncols)))
    return fig


def _save(fig: MplFigure, path: Path) -> Path:
    """:func:`save_figure`, with a folder that cannot be written as one line (and no half-written file)."""
    if path.parent.exists() and not path.parent.is_dir():
        raise CampaignError(f"--out {path.parent}: is a file, not a folder")
    try:
        return save_figure(fig, path)
    except OSError as err:
        with contextlib.suppress(OSError):
            path.unlink(missing_ok=True)
        raise CampaignError(f"cannot write the figure {path} ({err.strerror or err}): choose --out") from None


def plot_campaign(campaign: Campaign, results_dir: str | Path, out_dir: str | Path) -> list[Path]:
    """Draws every figure of ``campaign`` that has results into ``out_dir/<figure>.png``; returns the
    files written.

    Raises:
        CampaignError: the results folder is missing or holds no run of the campaign.
    """
    results_dir = Path(results_dir)
    if not results_dir.is_dir():
        raise CampaignError(f"{results_dir}: no results folder (the runner copies each run's results there)")
    written = []
    for figure in campaign.figures:
        try:
            fig = draw_figure(campaign, figure, results_dir)
        except PlotInputError as err:
            raise CampaignError(f"figure {figure.name}: {err}") from None
        if fig is not None:
            written.append(_save(fig, Path(out_dir) / f"{figure.name}.png"))
    if not written and campaign.figures:
        raise no_results(campaign, results_dir)
    return written
