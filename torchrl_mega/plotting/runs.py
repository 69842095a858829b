"""``train.py`` run directories: finding them, reading their configs and scalar logs, grouping them.

A run directory (one ``python train.py ...``) holds ``.hydra/config.yaml`` (the composed config) and
``logs/scalars/<metric>.csv`` (torchrl's CSVLogger: ``env_step,value`` lines, no header); a Hydra multirun
puts one run directory per job under its sweep directory. This module finds run directories under any
paths, loads their configs and scalars, groups them by dotted config keys (``selector.name``) and writes
their values as tables.

In the examples of :mod:`torchrl_mega.plotting`, ``sweep`` is a multirun's sweep directory (a path such as
``multirun/2026-01-01/12-00-00``) of 2 selectors (``env``, ``mega``) x 2 seeds, and ``run_dir`` its job 2, a
PointMaze run whose checkpoint holds its replay buffer (the test suite makes small ones to run them).

Example:
    >>> from torchrl_mega.plotting.runs import group_runs, load_runs
    >>> groups = group_runs(load_runs([sweep]), ["selector.name"])
    >>> [(key, len(runs)) for key, runs in groups.items()]
    [(('env',), 2), (('mega',), 2)]
"""

from __future__ import annotations

import csv
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from torchrl_mega.scalars import parse_row

__all__ = [
    "CONFIG_FILE",
    "SCALARS_DIR",
    "PlotInputError",
    "Run",
    "Series",
    "config_get",
    "find_runs",
    "group_label",
    "group_runs",
    "load_config",
    "load_run",
    "load_runs",
    "read_scalars",
    "tidy_table",
    "write_csv",
]

CONFIG_FILE = Path(".hydra") / "config.yaml"
SCALARS_DIR = Path("logs") / "scalars"
# Never descended into while looking for runs: big (replay memmaps) or never holding a run.
_SKIP_DIRS = {"checkpoint", "checkpoints", "checkpoint.old", "checkpoint.tmp", "logs", "__pycache__"}
_MISSING = object()  # config_get's "no default"
_ABSENT = object()  # group_runs' "this run lacks the key"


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


# -- finding and loading runs ------------------------------------------------------------------------------
def _natural_key(name: str) -> list[Any]:
    # Multirun job directories are 0, 1, ..., 10: order them as numbers.
    return [int(tok) if tok.isdigit() else tok for tok in re.split(r"(\d+)", name)]


def _is_run(path: Path) -> bool:
    return (path / CONFIG_FILE).is_file()


def _runs_under(root: Path) -> list[Path]:
    # `root` itself if it is a run, else the topmost runs below it (a run's own folders are not searched).
    if _is_run(root):
        return [root]
    runs = []
    for dirpath, dirnames, _ in os.walk(root):
        here = Path(dirpath)
        if here != root and _is_run(here):
            runs.append(here)
            dirnames[:] = []
            continue
        dirnames[:] = sorted(
            (d for d in dirnames if not d.startswith(".") and d not in _SKIP_DIRS), key=_natural_key
        )
    return runs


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
        >>> [p.name for p in find_runs(sweep)]  # a sweep's jobs, in numeric order
        ['0', '1', '2', '3']
        >>> find_runs(run_dir) == [run_dir]
        True
    """
    if isinstance(paths, str | Path):
        paths = [paths]
    found: dict[Path, Path] = {}  # resolved -> as found, in order
    for raw in paths:
        root = Path(raw).expanduser()
        if not root.exists():
            raise PlotInputError(f"{root}: no such directory")
        if not root.is_dir():
            raise PlotInputError(f"{root}: not a directory (pass a run or multirun directory)")
        runs = _runs_under(root)
        if not runs:
            raise PlotInputError(f"{root}: no run directories under it (a run directory has {CONFIG_FILE})")
        for run in runs:
            found.setdefault(run.resolve(), run)
    return list(found.values())


def read_scalars(path: str | Path) -> Series:
    """Reads one CSVLogger scalar file (``env_step,value`` lines).

    The last line, if it is not terminated, may be half-written (a live run's) and is skipped unless it
    reads as a row. A step logged twice (the final evaluation at the last step, or steps re-logged after
    ``resume=``) keeps its last value.

    Args:
        path: the ``.csv`` file.

    Returns:
        The series, sorted by step.

    Raises:
        PlotInputError: a line that is not an ``env_step,value`` row (a damaged file), or no row at all.

    Example:
        >>> import tempfile
        >>> f = Path(tempfile.mkdtemp()) / "m.csv"
        >>> _ = f.write_text("100,0.5\\n200,0.25\\n200,0.75\\n30")
        >>> s = read_scalars(f)
        >>> s.steps.tolist(), s.values.tolist()
        ([100, 200], [0.5, 0.75])
    """
    rows: list[tuple[int, float]] = []
    try:
        lines = Path(path).read_bytes().splitlines(keepends=True)
    except OSError as err:
        raise PlotInputError(f"{path}: cannot read it ({err.strerror or err})") from None
    for number, line in enumerate(lines, 1):
        row = parse_row(line)
        if row is not None:
            rows.append(row)
        elif line.endswith((b"\n", b"\r")):  # (an unterminated last line: a live run's, half-written)
            raise PlotInputError(
                f"{path}: line {number} is not an 'env_step,value' row "
                f"({line.decode(errors='replace').strip()[:40]!r}): the file is damaged; restore it from a "
                "copy or delete that line"
            )
    if not rows:
        raise PlotInputError(
            f"{path}: no 'env_step,value' row in it (a damaged file); restore it or delete it"
        )
    steps = np.array([s for s, _ in rows], dtype=np.int64)
    values = np.array([v for _, v in rows], dtype=np.float64)
    # the last occurrence of each step: np.unique's first occurrence in the reversed arrays
    unique, index = np.unique(steps[::-1], return_index=True)
    return Series(unique, values[::-1][index])


def load_config(path: str | Path) -> dict[str, Any]:
    """A run directory's composed config (its ``.hydra/config.yaml``).

    Raises:
        PlotInputError: the file cannot be read or is not a mapping.

    Example:
        >>> load_config("/tmp/runs/pm_test")["selector"]["name"]  # doctest: +SKIP
        'env'
    """
    file = Path(path) / CONFIG_FILE
    try:
        config = yaml.safe_load(file.read_text())
    except (OSError, yaml.YAMLError) as err:
        raise PlotInputError(f"{file}: cannot read it ({type(err).__name__})") from None
    if not isinstance(config, dict):
        raise PlotInputError(f"{file}: not a mapping")
    return config


def load_run(path: str | Path) -> Run:
    """Loads a run directory's config and all its scalars.

    Args:
        path: the run directory.

    Returns:
        The run (``scalars`` is empty for a run that has logged nothing yet).

    Raises:
        PlotInputError: an unreadable config, or a damaged scalar file (:func:`read_scalars`).

    Example:
        >>> run = load_run(run_dir)
        >>> run.get("selector.name"), run.scalars["test_success"].steps[:2]
        ('mega', array([ 5000, 10000]))
    """
    path = Path(path)
    config = load_config(path)
    scalars_dir = path / SCALARS_DIR
    scalars = {}
    if scalars_dir.is_dir():
        scalars = {f.stem: read_scalars(f) for f in sorted(scalars_dir.glob("*.csv"))}
    return Run(path, config, scalars)


def load_runs(paths: str | Path | Iterable[str | Path]) -> list[Run]:
    """:func:`load_run` for every run :func:`find_runs` finds under ``paths``.

    Example:
        >>> runs = load_runs([sweep / "0", sweep / "1"])
        >>> len(runs), runs[1].get("seed")
        (2, 1)
    """
    return [load_run(p) for p in find_runs(paths)]


# -- config values and grouping ----------------------------------------------------------------------------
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
        >>> groups = group_runs(load_runs(sweep), ["selector.name"])
        >>> {k: len(v) for k, v in groups.items()}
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
        >>> rows = tidy_table(load_runs(sweep), ["seed"], ["test_success"])
        >>> len(rows), {k: v for k, v in rows[0].items() if k != "run"}
        (8, {'seed': 0, 'metric': 'test_success', 'env_step': 5000, 'value': 0.1})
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


def write_csv(rows: Sequence[Mapping[str, Any]], path: str | Path) -> Path:
    """Writes rows (dicts with the same keys) as a CSV file with a header, creating parent folders.

    Example:
        >>> import tempfile
        >>> path = write_csv([{"a": 1, "b": 2.5}], Path(tempfile.mkdtemp()) / "rows.csv")
        >>> path.read_text().splitlines()
        ['a,b', '1,2.5']
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]) if rows else [])
        writer.writeheader()
        writer.writerows(rows)
    return path
