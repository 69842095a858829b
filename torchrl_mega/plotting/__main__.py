"""Figures from ``train.py`` run directories.

    python -m torchrl_mega.plotting curves PATH... [--group selector.name] [--metrics test_success ...]
        [--align shared|interp|union] [--smooth K] [--out curves.png] [--table curves.csv]
    python -m torchrl_mega.plotting coverage RUN_DIR [--steps 50k 100k 150k] [--trajectories 10]
        [--every 25000] [--out coverage.png]

``curves``: mean ± 1 std across the runs (seeds) of each group, one panel per metric, against env steps.
PATH is a run directory, a multirun sweep directory or any folder above them; several may be given.
``coverage``: a PointMaze run's achieved goals up to each step, drawn on the maze (from its checkpoint).

Bad input (a path without runs, an unknown metric or config key) ends with one ``error: ...`` line on
stderr and exit status 2.

Example:
    >>> import tempfile
    >>> from pathlib import Path
    >>> out = Path(tempfile.mkdtemp()) / "curves.png"
    >>> main(["curves", str(sweep), "--out", str(out)]), out.is_file()  # doctest: +ELLIPSIS
    (...0, True)
"""

from __future__ import annotations

import argparse
import re
import sys
from collections.abc import Sequence

from torchrl_mega.plotting.coverage import cells_reached_curve, plot_coverage
from torchrl_mega.plotting.curves import format_steps, plot_curves, save_figure
from torchrl_mega.plotting.runs import PlotInputError, load_runs, write_csv
from torchrl_mega.plotting.statistics import DEFAULT_METRICS, compute_curves, curves_table


def parse_steps(text: str) -> int:
    """``"50000"``, ``"50_000"``, ``"50k"``, ``"1.5M"`` -> env steps.

    Example:
        >>> parse_steps("50k"), parse_steps("1.5M"), parse_steps("2500")
        (50000, 1500000, 2500)
    """
    m = re.fullmatch(r"\s*([0-9][0-9_]*(?:\.[0-9]+)?)\s*([kKmM]?)\s*", text)
    if m is None:
        raise argparse.ArgumentTypeError(f"not a step count: {text!r} (e.g. 50000, 50k, 1.5M)")
    scale = {"": 1, "k": 1_000, "m": 1_000_000}[m.group(2).lower()]
    return int(round(float(m.group(1).replace("_", "")) * scale))


def _curves(args: argparse.Namespace) -> int:
    runs = load_runs(args.paths)
    metrics = args.metrics if args.metrics is not None else list(DEFAULT_METRICS)
    curves, skipped = compute_curves(
        runs,
        args.group,
        metrics,
        strict=args.metrics is not None,
        how=args.align,
        smoothing=args.smooth,
        ddof=args.ddof,
    )
    for metric in skipped:
        if any(len(run.scalars.get(metric, ())) for run in runs):
            why = f"no group's runs share a logged step of '{metric}' (try --align union)"
        else:
            why = f"no run logged '{metric}'"
        print(f"note: {why}; skipped", file=sys.stderr)
    groups = {c.label for cs in curves.values() for c in cs}
    legend_title = " / ".join(args.group) if args.group else None
    fig = plot_curves(curves, ncols=args.ncols, title=args.title, legend_title=legend_title)
    out = save_figure(fig, args.out, dpi=args.dpi)
    for metric, cs in curves.items():
        for c in cs:
            print(
                f"{metric} [{c.label}]: {c.mean[-1]:.4g} ± {c.std[-1]:.3g} at {format_steps(c.steps[-1])} "
                f"env steps ({int(c.n[-1])} of {len(c.runs)} runs, {c.steps.size} points)"
            )
    if args.table is not None:
        print(f"table: {write_csv(curves_table(curves), args.table)}")
    print(f"figure: {out} ({len(curves)} panels, {len(groups)} groups, {len(runs)} runs)")
    return 0


def _coverage(args: argparse.Namespace) -> int:
    fig = plot_coverage(args.run_dir, args.steps, trajectories=args.trajectories, max_points=args.max_points)
    out = save_figure(fig, args.out, dpi=args.dpi)
    if args.every is not None:
        steps, cells = cells_reached_curve(args.run_dir, args.every)
        print("env steps,cells reached")
        for s, c in zip(steps.tolist(), cells.tolist(), strict=True):
            print(f"{s},{c}")
    for ax in fig.axes:
        print(ax.get_title().replace("\n", ": "))
    print(f"figure: {out}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The ``python -m torchrl_mega.plotting`` argument parser (subcommands ``curves`` and ``coverage``)."""
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_mega.plotting", description=__doc__.split("\n")[0]
    )
    sub = parser.add_subparsers(dest="command", required=True)

    c = sub.add_parser("curves", help="mean ± 1 std learning curves across seeds")
    c.add_argument(
        "paths", nargs="+", help="run directories, multirun sweep directories or folders above them"
    )
    c.add_argument(
        "--group",
        nargs="*",
        default=["selector.name"],
        metavar="KEY",
        help="dotted config keys to group runs by (default: selector.name; none: one group per run)",
    )
    c.add_argument(
        "--metrics",
        nargs="+",
        default=None,
        metavar="METRIC",
        help=f"scalars, one panel each (default: {' '.join(DEFAULT_METRICS)}, skipping unlogged ones)",
    )
    c.add_argument(
        "--align",
        choices=["shared", "interp", "union"],
        default="shared",
        help="seed alignment: steps all seeds logged (default), interpolation on their common range, "
        "or every step with the seeds that have it",
    )
    c.add_argument(
        "--smooth", type=int, default=0, metavar="K", help="moving-average half-width in logged points"
    )
    c.add_argument("--ddof", type=int, choices=[0, 1], default=0, help="std degrees of freedom (default 0)")
    c.add_argument("--ncols", type=int, default=4, help="panels per row")
    c.add_argument("--title", default=None)
    c.add_argument("--out", default="curves.png", help="figure file (png, pdf, svg, ...)")
    c.add_argument("--table", default=None, metavar="CSV", help="also write the curves as a CSV table")
    c.add_argument("--dpi", type=int, default=150)
    c.set_defaults(func=_curves)

    v = sub.add_parser("coverage", help="PointMaze achieved goals up to given env steps")
    v.add_argument("run_dir", help="one PointMaze run directory with a checkpoint")
    v.add_argument(
        "--steps",
        nargs="+",
        type=parse_steps,
        default=None,
        metavar="STEP",
        help="env steps, one panel each (default: 1/4, 1/2, 3/4 and all of the stored transitions)",
    )
    v.add_argument("--trajectories", type=int, default=0, metavar="K", help="draw the last K episodes' paths")
    v.add_argument("--max-points", type=int, default=20_000, help="goals drawn per panel (subsampled)")
    v.add_argument(
        "--every", type=parse_steps, default=None, help="also print cells reached every this many steps"
    )
    v.add_argument("--out", default="coverage.png", help="figure file (png, pdf, svg, ...)")
    v.add_argument("--dpi", type=int, default=150)
    v.set_defaults(func=_coverage)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Runs the command line; returns the exit status (2 with one ``error:`` line for bad input)."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except PlotInputError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
