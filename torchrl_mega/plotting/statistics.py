"""Seed statistics of learning curves: smoothing, aligning seeds on one env-step grid, mean ± std.

Each group of runs (:func:`~torchrl_mega.plotting.runs.group_runs`) becomes one :class:`Curve` per metric:
its seeds are smoothed (optionally), put on a common env-step grid (:func:`align`) and reduced to the mean,
standard deviation and number of seeds per step (:func:`mean_std`), as in the paper's figures (which follow
Plappert et al., 2018). NumPy only, NaN-aware, and warning-free under ``np.errstate`` (thread-safe).

Example:
    >>> from torchrl_mega.plotting.runs import load_runs
    >>> curves, skipped = compute_curves(load_runs(sweep), ["selector.name"])
    >>> [(c.label, c.n.tolist()) for c in curves["test_success"]]  # two seeds per selector at each step
    [('env', [2, 2]), ('mega', [2, 2])]
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np

from torchrl_mega.plotting.runs import PlotInputError, Run, Series, group_label, group_runs

__all__ = [
    "DEFAULT_METRICS",
    "AlignMode",
    "Curve",
    "aggregate",
    "align",
    "compute_curves",
    "curves_table",
    "mean_std",
    "smooth",
]

DEFAULT_METRICS: tuple[str, ...] = ("test_success", "intrinsic_success", "ag_entropy", "omega_alpha")

AlignMode = Literal["shared", "interp", "union"]


@dataclass
class Curve:
    """One group's aggregate of one metric: ``mean``, ``std`` and ``n`` (seeds with a value) per step.

    ``values`` is the aligned ``[runs, steps]`` matrix the statistics come from (NaN where a run has no
    value, only possible with ``align="union"``); ``runs`` are the run directories, in its row order.
    """

    metric: str
    label: str
    group: tuple[Any, ...]
    steps: np.ndarray
    mean: np.ndarray
    std: np.ndarray
    n: np.ndarray
    values: np.ndarray
    runs: list[Path]


def smooth(series: Series, halfwidth: int) -> Series:
    """Centred moving average over ``2 * halfwidth + 1`` logged points (fewer at the ends); NaN-aware.

    The paper's plotting logic (Plappert et al., 2018) smooths each seed's curve before averaging;
    ``halfwidth=0`` returns the series unchanged.

    Example:
        >>> s = smooth(Series(np.arange(4), np.array([0.0, 1.0, 2.0, 7.0])), 1)
        >>> s.values.tolist()
        [0.5, 1.0, 3.3333333333333335, 4.5]
    """
    if halfwidth <= 0 or len(series) == 0:
        return series
    v = series.values
    ok = ~np.isnan(v)
    # window sums from cumulative sums of the values (NaN as 0) and of the non-NaN indicator
    csum = np.concatenate([[0.0], np.cumsum(np.where(ok, v, 0.0))])
    ccount = np.concatenate([[0], np.cumsum(ok)])
    i = np.arange(v.size)
    lo = np.maximum(i - halfwidth, 0)
    hi = np.minimum(i + halfwidth + 1, v.size)
    count = ccount[hi] - ccount[lo]
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(count > 0, (csum[hi] - csum[lo]) / count, np.nan)
    return Series(series.steps, out)


def align(series: Sequence[Series], how: AlignMode = "shared") -> tuple[np.ndarray, np.ndarray]:
    """Puts several seeds' series on one env-step grid.

    Args:
        series: one series per seed.
        how: ``"shared"``: only the steps every seed logged (exact values, no interpolation; runs of
            unequal length are cut to the shortest). ``"interp"``: every step any seed logged within the
            range all seeds cover, each seed linearly interpolated there. ``"union"``: every step any seed
            logged, NaN where a seed has no value (the statistics then use the seeds that have one).

    Returns:
        ``(steps [T], values [len(series), T])``.

    Example:
        >>> a = Series(np.array([0, 10, 20]), np.array([0.0, 1.0, 2.0]))
        >>> b = Series(np.array([0, 5, 10]), np.array([4.0, 5.0, 6.0]))
        >>> align([a, b])[0].tolist()
        [0, 10]
        >>> steps, values = align([a, b], "interp")
        >>> steps.tolist(), values[0].tolist()
        ([0, 5, 10], [0.0, 0.5, 1.0])
    """
    if how not in ("shared", "interp", "union"):
        raise ValueError(f"how must be 'shared', 'interp' or 'union', not {how!r}")
    if not series:
        raise ValueError("align needs at least one series")
    grid = np.unique(np.concatenate([s.steps for s in series]))
    out = np.full((len(series), grid.size), np.nan)
    for row, s in zip(out, series, strict=True):
        ok = ~np.isnan(s.values)
        steps, values = s.steps[ok], s.values[ok]
        if steps.size == 0:
            continue
        if how == "interp":
            inside = (grid >= steps[0]) & (grid <= steps[-1])
            row[inside] = np.interp(grid[inside], steps, values)
        else:
            row[np.searchsorted(grid, steps)] = values
    missing = np.isnan(out)
    keep = ~missing.all(axis=0) if how == "union" else ~missing.any(axis=0)
    return grid[keep], out[:, keep]


def mean_std(values: np.ndarray, ddof: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-column mean, standard deviation and count of the non-NaN entries of ``values [runs, steps]``.

    (``np.nanmean`` / ``np.nanstd`` compute the same but warn through the global ``warnings`` filters on
    empty columns; ``np.errstate`` here is thread-local.)

    Args:
        values: the aligned matrix.
        ddof: 0 for the population std (as ``np.std``), 1 for the sample std; a column with at most
            ``ddof`` values gets std 0.

    Example:
        >>> m, s, n = mean_std(np.array([[1.0, 2.0], [3.0, np.nan]]))
        >>> m.tolist(), s.tolist(), n.tolist()
        ([2.0, 2.0], [1.0, 0.0], [2, 1])
    """
    ok = ~np.isnan(values)
    n = ok.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(ok, values, 0.0).sum(axis=0) / n
        dev = np.where(ok, values - mean, 0.0)
        var = (dev**2).sum(axis=0) / np.maximum(n - ddof, 1)
    std = np.where(n > ddof, np.sqrt(var), 0.0)
    return mean, std, n


def aggregate(
    runs: Sequence[Run],
    metric: str,
    *,
    how: AlignMode = "shared",
    smoothing: int = 0,
    ddof: int = 0,
    label: str | None = None,
    group: tuple[Any, ...] = (),
) -> Curve | None:
    """Mean and std of ``metric`` across the runs that logged it.

    Args:
        runs: the runs of one group (seeds).
        metric: scalar name.
        how: alignment (see :func:`align`).
        smoothing: :func:`smooth` half-width applied to each run first (0: none).
        ddof: see :func:`mean_std`.
        label: legend label; defaults to ``group_label(group)``.
        group: the group's config values.

    Returns:
        The curve, or None when no run logged the metric (or the runs share no step).

    Example:
        >>> from torchrl_mega.plotting.runs import load_runs
        >>> curve = aggregate(load_runs([sweep / "0", sweep / "1"]), "test_success")
        >>> curve.steps.tolist(), curve.mean.round(3).tolist(), curve.std.round(3).tolist()
        ([5000, 10000], [0.15, 0.3], [0.05, 0.1])
    """
    have = [run for run in runs if len(run.scalars.get(metric, ())) > 0]
    if not have:
        return None
    steps, values = align([smooth(run.scalars[metric], smoothing) for run in have], how)
    if steps.size == 0:
        return None
    mean, std, n = mean_std(values, ddof)
    return Curve(
        metric=metric,
        label=group_label(group) if label is None else label,
        group=group,
        steps=steps,
        mean=mean,
        std=std,
        n=n,
        values=values,
        runs=[run.path for run in have],
    )


def compute_curves(
    runs: Sequence[Run],
    group_by: Sequence[str] = ("selector.name",),
    metrics: Sequence[str] = DEFAULT_METRICS,
    *,
    strict: bool = False,
    how: AlignMode = "shared",
    smoothing: int = 0,
    ddof: int = 0,
) -> tuple[dict[str, list[Curve]], list[str]]:
    """Groups ``runs`` and aggregates each metric per group.

    Args:
        runs: loaded runs.
        group_by: dotted config keys to group by (see :func:`~torchrl_mega.plotting.runs.group_runs`).
        metrics: scalar names, one panel each.
        strict: raise for a metric no run logged instead of skipping it.
        how: alignment (see :func:`align`).
        smoothing: per-run smoothing half-width (see :func:`smooth`).
        ddof: see :func:`mean_std`.

    Returns:
        ``(metric -> curves, one per group that logged it, skipped metrics)``.

    Raises:
        PlotInputError: unknown config key, a metric no run logged (``strict``) or no metric left at all.

    Example:
        >>> from torchrl_mega.plotting.runs import load_runs
        >>> curves, skipped = compute_curves(load_runs(sweep), ["selector.name"])
        >>> sorted(curves), skipped  # the default metrics these runs did not log are skipped
        (['ag_entropy', 'test_success'], ['intrinsic_success', 'omega_alpha'])
    """
    if not runs:
        raise PlotInputError("no runs to plot")
    groups = group_runs(runs, group_by)
    logged = sorted({m for run in runs for m, s in run.scalars.items() if len(s) > 0})
    curves: dict[str, list[Curve]] = {}
    skipped: list[str] = []
    for metric in metrics:
        if metric not in logged:
            if strict:
                raise PlotInputError(
                    f"unknown metric '{metric}': no run logged it (logged: {', '.join(logged) or 'nothing'})"
                )
            skipped.append(metric)
            continue
        found = [
            aggregate(members, metric, how=how, smoothing=smoothing, ddof=ddof, group=key)
            for key, members in groups.items()
        ]
        found = [c for c in found if c is not None]
        if found:
            curves[metric] = found
        else:
            skipped.append(metric)
    if not curves:
        raise PlotInputError(
            f"none of the metrics {', '.join(metrics)} has data in these runs "
            f"(logged: {', '.join(logged) or 'nothing'})"
        )
    return curves, skipped


def curves_table(curves: Mapping[str, Sequence[Curve]]) -> list[dict[str, Any]]:
    """The aggregated curves as rows ``{"metric", "group", "env_step", "mean", "std", "n"}``.

    Example:
        >>> c = Curve("m", "g", ("g",), np.array([5]), np.array([1.0]), np.array([0.5]), np.array([2]),
        ...           np.zeros((2, 1)), [])
        >>> curves_table({"m": [c]})
        [{'metric': 'm', 'group': 'g', 'env_step': 5, 'mean': 1.0, 'std': 0.5, 'n': 2}]
    """
    rows = []
    for metric, cs in curves.items():
        for c in cs:
            points = zip(
                c.steps.astype(np.int64).tolist(),
                c.mean.astype(np.float64).tolist(),
                c.std.astype(np.float64).tolist(),
                c.n.astype(np.int64).tolist(),
                strict=True,
            )
            rows.extend(
                {"metric": metric, "group": c.label, "env_step": step, "mean": mean, "std": std, "n": n}
                for step, mean, std, n in points
            )
    return rows
