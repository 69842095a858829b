"""A campaign's numbers as a Markdown table, from its results folder alone: what docs/RESULTS.md quotes.

``python -m torchrl_mega.campaign pointmaze_explore table cells_reached@50k cell_entropy@150k
intrinsic_success@100k-150k`` prints one row per method: the seeds whose results exist, then each column's
mean +- std over them. A column is ``METRIC@STEP`` (the newest logged value at or before env step STEP),
``METRIC@A-B`` (the mean of the rows logged after A, up to B), ``METRIC`` (the newest value) or ``end`` (how
each seed ended: solved at which env step, or the budget). A run that ended before STEP (the success rule
stopped it) counts with its last value; an unfinished run that has not logged STEP yet is left out of that
column, and the seeds column names it.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from torchrl_mega.campaign.plots import last_step, method_runs, no_results
from torchrl_mega.campaign.spec import LOGGED_METRICS, Campaign, CampaignError, _close
from torchrl_mega.campaign.state import _read_json
from torchrl_mega.plotting.curves import format_steps
from torchrl_mega.plotting.runs import Run
from torchrl_mega.training.progress import SUMMARY_FILE

__all__ = ["Column", "campaign_table", "parse_column"]

_STEP = r"(\d+(?:\.\d+)?)([kKmM]?)"
_COLUMN = re.compile(rf"^(?P<metric>[A-Za-z_][\w]*)(?:@{_STEP}(?:-{_STEP})?)?$")


@dataclass(frozen=True)
class Column:
    """A column: ``metric`` at env step ``at`` (``None``: the newest), or its mean after ``at`` to ``to``."""

    metric: str
    at: int | None = None
    to: int | None = None

    @property
    def title(self) -> str:
        if self.metric == "end":
            return "end"
        if self.at is None:
            return self.metric
        span = format_steps(self.at) + (f"-{format_steps(self.to)}" if self.to is not None else "")
        return f"{self.metric} at {span}" if self.to is None else f"{self.metric}, mean {span}"


def _steps(number: str, unit: str) -> int:
    return int(round(float(number) * {"": 1, "k": 1e3, "m": 1e6}[unit.lower()]))


def parse_column(text: str) -> Column:
    """A :class:`Column` from ``METRIC``, ``METRIC@STEP``, ``METRIC@A-B`` or ``end``.

    Example:
        >>> parse_column("cells_reached@150k"), parse_column("intrinsic_success@100k-150k").to
        (Column(metric='cells_reached', at=150000, to=None), 150000)
    """
    match = _COLUMN.match(text.strip())
    if match is None:
        raise CampaignError(
            f"table column {text!r}: write METRIC, METRIC@STEP or METRIC@A-B (e.g. test_success@750k)"
        )
    metric, groups = match["metric"], match.groups()[1:]
    if metric == "end":
        if groups[0] is not None:
            raise CampaignError(f"table column {text!r}: 'end' takes no step")
        return Column("end")
    if metric not in LOGGED_METRICS:
        raise CampaignError(
            f"table column {text!r}: unknown metric {metric!r} ({_close(metric, LOGGED_METRICS)})"
        )
    at = _steps(groups[0], groups[1]) if groups[0] is not None else None
    to = _steps(groups[2], groups[3]) if groups[2] is not None else None
    if to is not None and to < at:
        raise CampaignError(f"table column {text!r}: the window ends before it starts")
    return Column(metric, at, to)


def _value(run: Run, column: Column, finished: bool) -> float | None:
    series = run.scalars.get(column.metric)
    if series is None or len(series) == 0:
        return None
    steps, values = series.steps, series.values
    if column.at is None:
        return float(values[-1])
    if column.to is not None:
        inside = (steps > column.at) & (steps <= column.to)
        reached = steps[-1] >= column.to or finished
        return float(values[inside].mean()) if inside.any() and reached else None
    if steps[-1] < column.at and not finished:
        return None  # (not there yet)
    before = steps <= column.at
    return float(values[before][-1]) if before.any() else None


def _number(values: list[float]) -> str:
    digits = 1 if max(abs(v) for v in values) >= 10 else 2
    mean = f"{np.mean(values):.{digits}f}"
    return mean if len(values) == 1 else f"{mean} +- {np.std(values):.{digits}f}"


def _end(run: Run, finished: bool) -> str:
    summary = _read_json(Path(run.path) / SUMMARY_FILE) or {}
    if not finished:
        return "unfinished"
    if summary.get("end") == "solved":
        return f"solved at {format_steps(int(summary.get('solved_at') or summary.get('env_steps', 0)))}"
    return f"budget ({format_steps(int(summary.get('env_steps', 0)))})"


def _seed(run: Run) -> str:
    return str(run.config.get("seed", Path(run.path).name))


def campaign_table(
    campaign: Campaign, results_dir: str | Path, columns: Sequence[str], methods: Sequence[str] | None = None
) -> str:
    """The Markdown table of ``columns`` (see :func:`parse_column`), one row per method with results.

    Raises:
        CampaignError: a malformed column, or no results of the campaign's runs.
    """
    parsed = [parse_column(c) for c in columns] or [Column("end")]
    names = list(methods or campaign.methods)
    for name in names:
        if name not in campaign.methods:
            raise CampaignError(f"table: unknown method {name!r} ({_close(name, list(campaign.methods))})")
    rows = []
    for name in names:
        finished, unfinished = method_runs(campaign, Path(results_dir), name)
        runs = [(r, True) for r in finished] + [(r, False) for r in unfinished]
        if not runs:
            continue
        seeds = ", ".join(
            _seed(r) + ("" if done else f" (at {format_steps(last_step(r))})") for r, done in runs
        )
        cells = [name, seeds]
        for column in parsed:
            if column.metric == "end":
                ends = [_end(r, done) for r, done in runs]
                same = len(ends) > 1 and len(set(ends)) == 1
                cells.append(f"{len(ends)} x {ends[0]}" if same else "; ".join(ends))
                continue
            values = [v for r, done in runs if (v := _value(r, column, done)) is not None]
            cells.append(_number(values) if values else "-")
        rows.append(cells)
    if not rows:
        raise no_results(campaign, results_dir)
    head = ["method", "seeds", *(c.title for c in parsed)]
    lines = [head, ["---"] * len(head), *rows]
    return "\n".join("| " + " | ".join(line) + " |" for line in lines)
