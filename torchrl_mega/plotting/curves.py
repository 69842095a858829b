"""Learning curves of ``train.py`` runs: mean ± 1 std across seeds against environment steps.

A run directory (one ``python train.py ...``) holds ``.hydra/config.yaml`` (the composed config) and
``logs/scalars/<metric>.csv`` (torchrl's CSVLogger: ``env_step,value`` lines, no header); a Hydra multirun
puts one run directory per job under its sweep directory. This module finds run directories under any
paths, loads their configs and scalars, groups them by dotted config keys (``selector.name``), aligns the
seeds of each group on a common env-step grid and draws the mean with a shaded ±1 standard deviation band,
one panel per metric, as in the paper's figures (which follow Plappert et al., 2018).

Only NumPy and matplotlib's object-oriented API are used (no pandas, no pyplot state), so figures can be
made under Agg, in threads and without a display.

Example:
    >>> from torchrl_mega.plotting.curves import compute_curves, group_runs, load_runs, plot_curves
    >>> runs = load_runs(["multirun/2026-01-01/12-00-00"])  # doctest: +SKIP
    >>> curves, skipped = compute_curves(runs, ["selector.name"])  # doctest: +SKIP
    >>> plot_curves(curves).savefig("curves.png")  # doctest: +SKIP
"""

from __future__ import annotations

import csv
import math
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.ticker import FuncFormatter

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

DEFAULT_METRICS: tuple[str, ...] = ("test_success", "intrinsic_success", "ag_entropy", "omega_alpha")

#: Axis labels for the metrics ``train.py`` logs; any other metric is labelled by its name.
METRIC_LABELS: dict[str, str] = {
    "test_success": "Test success rate",
    "train_success": "Train success rate",
    "intrinsic_success": "Intrinsic success rate",
    "intrinsic_success_last10": "Intrinsic success (last 10 episodes)",
    "ag_entropy": "Achieved-goal entropy",
    "omega_alpha": "OMEGA α",
    "omega_kl": "KL(p_dg || p_ag)",
    "cutoff": "Q cutoff",
    "loss_critic": "Critic loss",
    "loss_actor": "Actor loss",
    "env_steps_per_s": "Env steps / s",
    "buffer_size": "Replay buffer size",
}

CONFIG_FILE = Path(".hydra") / "config.yaml"
SCALARS_DIR = Path("logs") / "scalars"
# Never descended into while looking for runs: big (replay memmaps) or never holding a run.
_SKIP_DIRS = {"checkpoint", "checkpoints", "checkpoint.old", "checkpoint.tmp", "logs", "__pycache__"}
_MISSING = object()  # config_get's "no default"
_ABSENT = object()

AlignMode = Literal["shared", "interp", "union"]


class PlotInputError(ValueError):
    """Bad input for a figure (no runs under a path, unknown metric or config key); a one-line message."""


@dataclass(frozen=True)
class Series:
    """One logged scalar of one run: ``steps`` (int64, increasing, unique) and ``values`` (float64)."""

    steps: np.ndarray
    values: np.ndarray

    def __len__(self) -> int:
        return int(self.steps.size)


@dataclass
class Run:
    """A run directory with its composed config and every scalar it logged (``metric -> Series``)."""

    path: Path
    config: dict[str, Any]
    scalars: dict[str, Series]

    @property
    def name(self) -> str:
        return str(self.path)

    def get(self, key: str, default: Any = _MISSING) -> Any:
        """The config value at a dotted ``key`` (see :func:`config_get`)."""
        return config_get(self.config, key, default)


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


# -- finding and loading runs ------------------------------------------------------------------------------
def _natural_key(name: str) -> list[Any]:
    # Multirun job directories are 0, 1, ..., 10: order them as numbers.
    return [int(tok) if tok.isdigit() else tok for tok in re.split(r"(\d+)", name)]


def _is_run(path: Path) -> bool:
    return (path / CONFIG_FILE).is_file()


def find_runs(paths: str | Path | Iterable[str | Path]) -> list[Path]:
    """Run directories (holding ``.hydra/config.yaml``) at or under each of ``paths``.

    Each path may be a run directory, a multirun sweep directory (``<sweep>/<job>/``) or any folder above
    them. Runs come in the order of ``paths``, job numbers in numeric order; duplicates are dropped.

    Args:
        paths: one path or several.

    Returns:
        The run directories.

    Raises:
        PlotInputError: a path does not exist, is not a directory or has no run under it.

    Example:
        >>> find_runs("/tmp/runs/pm_test")  # doctest: +SKIP
        [PosixPath('/tmp/runs/pm_test')]
    """
    if isinstance(paths, str | Path):
        paths = [paths]
    found: list[Path] = []
    seen: set[Path] = set()
    for raw in paths:
        root = Path(raw).expanduser()
        if not root.exists():
            raise PlotInputError(f"{root}: no such directory")
        if not root.is_dir():
            raise PlotInputError(f"{root}: not a directory (pass a run or multirun directory)")
        runs = [root] if _is_run(root) else []
        if not runs:
            for dirpath, dirnames, _ in os.walk(root):
                here = Path(dirpath)
                if here != root and _is_run(here):
                    runs.append(here)
                    dirnames[:] = []
                    continue
                dirnames[:] = sorted(
                    (d for d in dirnames if not d.startswith(".") and d not in _SKIP_DIRS), key=_natural_key
                )
        if not runs:
            raise PlotInputError(f"{root}: no run directories under it (a run directory has {CONFIG_FILE})")
        for run in runs:
            if run.resolve() not in seen:
                seen.add(run.resolve())
                found.append(run)
    return found


def read_scalars(path: str | Path) -> Series:
    """Reads one CSVLogger scalar file (``env_step,value`` lines).

    Unparsable lines (e.g. the half-written last line of a live run) are skipped. A step logged twice (the
    final evaluation at the last step, or steps re-logged after ``resume=``) keeps its last value.

    Args:
        path: the ``.csv`` file.

    Returns:
        The series, sorted by step.

    Example:
        >>> import tempfile
        >>> f = Path(tempfile.mkdtemp()) / "m.csv"
        >>> _ = f.write_text("100,0.5\\n200,0.25\\n200,0.75\\n30")
        >>> s = read_scalars(f)
        >>> s.steps.tolist(), s.values.tolist()
        ([100, 200], [0.5, 0.75])
    """
    steps: list[int] = []
    values: list[float] = []
    with open(path, newline="") as fh:
        for row in csv.reader(fh):
            if len(row) != 2:
                continue
            try:
                step, value = int(float(row[0])), float(row[1])
            except ValueError:
                continue
            steps.append(step)
            values.append(value)
    st = np.asarray(steps, dtype=np.int64)
    va = np.asarray(values, dtype=np.float64)
    # last occurrence of each step: unique over the reversed arrays
    uniq, idx = np.unique(st[::-1], return_index=True)
    return Series(uniq, va[::-1][idx])


def load_run(path: str | Path) -> Run:
    """Loads a run directory's config and all its scalars.

    Args:
        path: the run directory.

    Returns:
        The run (``scalars`` is empty for a run that has logged nothing yet).

    Example:
        >>> run = load_run("/tmp/runs/pm_test")  # doctest: +SKIP
        >>> run.get("selector.name"), run.scalars["test_success"].steps[:2]  # doctest: +SKIP
        ('env', array([ 5000, 10000]))
    """
    path = Path(path)
    try:
        config = yaml.safe_load((path / CONFIG_FILE).read_text())
    except (OSError, yaml.YAMLError) as err:
        raise PlotInputError(f"{path / CONFIG_FILE}: cannot read it ({type(err).__name__})") from None
    if not isinstance(config, dict):
        raise PlotInputError(f"{path / CONFIG_FILE}: not a mapping")
    scalars_dir = path / SCALARS_DIR
    scalars = {}
    if scalars_dir.is_dir():
        for csv_file in sorted(scalars_dir.glob("*.csv")):
            scalars[csv_file.stem] = read_scalars(csv_file)
    return Run(path, config, scalars)


def load_runs(paths: str | Path | Iterable[str | Path]) -> list[Run]:
    """:func:`load_run` for every run :func:`find_runs` finds under ``paths``.

    Example:
        >>> runs = load_runs(["sweep_a", "sweep_b"])  # doctest: +SKIP
    """
    return [load_run(p) for p in find_runs(paths)]


def config_get(config: Mapping[str, Any], key: str, default: Any = _MISSING) -> Any:
    """The value at a dotted ``key`` of a nested config (``"selector.name"``).

    Args:
        config: the config mapping.
        key: dotted key.
        default: returned when the key is missing; without it a missing key raises ``KeyError``.

    Example:
        >>> config_get({"selector": {"name": "mega"}}, "selector.name")
        'mega'
        >>> config_get({"selector": {"name": "mega"}}, "density.name", None) is None
        True
    """
    node: Any = config
    for part in key.split("."):
        if not isinstance(node, Mapping) or part not in node:
            if default is _MISSING:
                raise KeyError(key)
            return default
        node = node[part]
    return node


def _known_keys(runs: Sequence[Run], key: str) -> str:
    # The keys at the deepest level of `key` that some run has: the likely intended spelling.
    parts = key.split(".")
    for depth in range(len(parts) - 1, -1, -1):
        prefix = ".".join(parts[:depth])
        options: set[str] = set()
        for run in runs:
            node = run.get(prefix, None) if prefix else run.config
            if isinstance(node, Mapping):
                options.update(str(k) for k in node)
        if options:
            where = f"'{prefix}' has" if prefix else "top-level keys are"
            return f"{where}: {', '.join(sorted(options))}"
    return "the runs' configs are empty"


def _hashable(value: Any) -> Any:
    if isinstance(value, list | tuple):
        return tuple(_hashable(v) for v in value)
    if isinstance(value, Mapping):
        return tuple(sorted((str(k), _hashable(v)) for k, v in value.items()))
    return value


def _format_value(value: Any) -> str:
    if value is None:
        return "(unset)"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, tuple):
        return "[" + ", ".join(_format_value(v) for v in value) + "]"
    return str(value)


def group_runs(runs: Sequence[Run], keys: Sequence[str]) -> dict[tuple[Any, ...], list[Run]]:
    """Groups runs by the values of dotted config ``keys``; groups in order of first appearance.

    A run without one of the keys (while others have it) is grouped under ``None`` for it. With no keys
    every run is its own group, keyed by its path below the runs' common folder.

    Args:
        runs: loaded runs.
        keys: dotted config keys, e.g. ``["selector.name"]`` or ``["selector.name", "env.name"]``.

    Returns:
        ``group values -> runs``; list values (``agent.hidden``) become tuples.

    Raises:
        PlotInputError: no run has one of the keys.

    Example:
        >>> groups = group_runs(load_runs("sweep"), ["selector.name"])  # doctest: +SKIP
        >>> {k: len(v) for k, v in groups.items()}  # doctest: +SKIP
        {('env',): 2, ('mega',): 2}
    """
    if not keys:  # label each run by its path below the runs' common folder (the job number in a sweep)
        parent = Path(os.path.commonpath([run.path.resolve() for run in runs])) if runs else Path()
        names = [str(run.path.resolve().relative_to(parent)) if len(runs) > 1 else run.name for run in runs]
        return {(name,): [run] for name, run in zip(names, runs, strict=True)}
    for key in keys:
        if all(run.get(key, _ABSENT) is _ABSENT for run in runs):
            raise PlotInputError(f"unknown config key '{key}': no run has it ({_known_keys(runs, key)})")
    groups: dict[tuple[Any, ...], list[Run]] = {}
    for run in runs:
        groups.setdefault(tuple(_hashable(run.get(key, None)) for key in keys), []).append(run)
    return groups


def group_label(group: tuple[Any, ...]) -> str:
    """A legend label for a :func:`group_runs` key: its values joined by ``" / "``.

    Example:
        >>> group_label(("mega", "pointmaze"))
        'mega / pointmaze'
    """
    return " / ".join(_format_value(v) for v in group)


# -- alignment and statistics ------------------------------------------------------------------------------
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
    for i, s in enumerate(series):
        ok = ~np.isnan(s.values)
        steps, values = s.steps[ok], s.values[ok]
        if steps.size == 0:
            continue
        if how == "interp":
            inside = (grid >= steps[0]) & (grid <= steps[-1])
            out[i, inside] = np.interp(grid[inside], steps, values)
        else:
            out[i, np.searchsorted(grid, steps)] = values
    keep = ~np.isnan(out).all(axis=0) if how == "union" else ~np.isnan(out).any(axis=0)
    return grid[keep], out[:, keep]


def mean_std(values: np.ndarray, ddof: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-column mean, standard deviation and count of the non-NaN entries of ``values [runs, steps]``.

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
        >>> curve = aggregate(load_runs("sweep"), "test_success")  # doctest: +SKIP
        >>> curve.steps, curve.mean, curve.std  # doctest: +SKIP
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
        group_by: dotted config keys to group by (see :func:`group_runs`).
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
        >>> curves, skipped = compute_curves(load_runs("sweep"), ["selector.name"])  # doctest: +SKIP
        >>> skipped  # doctest: +SKIP
        ['omega_alpha']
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
        curves[metric] = [c for c in found if c is not None]
        if not curves[metric]:
            del curves[metric]
            skipped.append(metric)
    if not curves:
        raise PlotInputError(
            f"none of the metrics {', '.join(metrics)} has data in these runs "
            f"(logged: {', '.join(logged) or 'nothing'})"
        )
    return curves, skipped


# -- drawing -----------------------------------------------------------------------------------------------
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
        >>> save_figure(Figure(), "/tmp/empty_figure.png").name
        'empty_figure.png'
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    return path


# -- tables ------------------------------------------------------------------------------------------------
def tidy_table(
    runs: Sequence[Run], keys: Sequence[str] = (), metrics: Sequence[str] | None = None
) -> list[dict[str, Any]]:
    """Every logged value of ``runs`` as rows ``{"run", *keys, "metric", "env_step", "value"}``.

    Args:
        runs: loaded runs.
        keys: dotted config keys to add as columns (None where a run lacks one).
        metrics: metrics to include (all when None).

    Example:
        >>> rows = tidy_table(load_runs("sweep"), ["seed"], ["test_success"])  # doctest: +SKIP
        >>> rows[0]  # doctest: +SKIP
        {'run': 'sweep/0', 'seed': 0, 'metric': 'test_success', 'env_step': 100, ...}
    """
    rows = []
    for run in runs:
        columns = {key: run.get(key, None) for key in keys}
        for metric, series in run.scalars.items():
            if metrics is not None and metric not in metrics:
                continue
            for step, value in zip(series.steps.tolist(), series.values.tolist(), strict=True):
                rows.append({"run": run.name, **columns, "metric": metric, "env_step": step, "value": value})
    return rows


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
            for i in range(c.steps.size):
                rows.append(
                    {
                        "metric": metric,
                        "group": c.label,
                        "env_step": int(c.steps[i]),
                        "mean": float(c.mean[i]),
                        "std": float(c.std[i]),
                        "n": int(c.n[i]),
                    }
                )
    return rows


def write_csv(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """Writes rows (dicts with the same keys) as a CSV file with a header.

    Example:
        >>> write_csv([{"a": 1, "b": 2.5}], "/tmp/rows_example.csv").read_text().splitlines()
        ['a,b', '1,2.5']
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        fields = list(rows[0]) if rows else []
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)
    return path
