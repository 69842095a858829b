"""Coverage of the PointMaze by achieved goals, from the replay buffers of finished runs.

    python benchmarks/pointmaze_coverage.py --runs mega=RUN_DIR [mega=RUN_DIR2 ...] env=RUN_DIR3 ... \
        [--every 25000] [--out docs/figures/pointmaze_coverage.png] [--curve-out cells.png]

Each run's final checkpoint holds its whole replay buffer; episodes are stored in the order they finished,
so slot k is (within a few episodes) env step k. For each label the script prints the number of the 100
maze cells reached by achieved goals after every ``--every`` env steps (mean and per-seed), and draws the
last achieved goals of the first run of each label on the maze layout.
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path

import numpy as np
import torch
from matplotlib.figure import Figure

from torchrl_mega.density import KDEDensity
from torchrl_mega.plotting import achieved_goals, cells_reached_curve, plot_pointmaze


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", nargs="+", required=True, help="label=run_dir, repeat a label for seeds")
    parser.add_argument("--every", type=int, default=25_000)
    parser.add_argument("--last", type=int, default=20_000, help="achieved goals drawn per plot")
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--curve-out", type=Path, default=None, help="cells reached vs steps figure")
    parser.add_argument(
        "--entropy",
        action="store_true",
        help="also the achieved-goal entropy in goal units at each step, for every run (HER included): a KDE "
        "(bandwidth 0.1 on z-scored goals) fitted on 10,000 goals drawn from those stored so far, evaluated "
        "on 500 of its own samples plus the log-std of the z-scoring, as the reference logs it",
    )
    args = parser.parse_args()
    runs: dict[str, list[Path]] = defaultdict(list)
    for item in args.runs:
        label, path = item.split("=", 1)
        runs[label].append(Path(path))
    curves = {
        label: [list(zip(*cells_reached_curve(p, args.every), strict=True)) for p in paths]
        for label, paths in runs.items()
    }
    print("| env steps | " + " | ".join(f"{label} cells (mean; per seed)" for label in runs) + " |")
    print("|---|" + "---|" * len(runs))
    length = min(len(c) for cs in curves.values() for c in cs)
    for i in range(length):
        row = [f"{curves[next(iter(runs))][0][i][0]:,}"]
        for label in runs:
            values = [c[i][1] for c in curves[label]]
            row.append(f"{np.mean(values):.1f}; {', '.join(map(str, values))}")
        print("| " + " | ".join(row) + " |")
    if args.entropy:  # at the cells table's steps: multiples of --every, then the first run's last step
        print_entropy(runs, [int(c[0]) for c in curves[next(iter(runs))][0][:length]])
    if args.curve_out is not None:
        fig = Figure(figsize=(6.0, 4.0))
        ax = fig.add_subplot(1, 1, 1)
        for label in runs:
            steps = np.array([c[0] for c in curves[label][0][:length]])
            cells = np.array([[c[1] for c in seed[:length]] for seed in curves[label]], dtype=float)
            mean, std = cells.mean(0), cells.std(0)
            ax.plot(steps, mean, label=f"{label} ({len(curves[label])} seeds)")
            ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
        ax.set_xlabel("env steps")
        ax.set_ylabel("maze cells reached (of 100)")
        ax.grid(alpha=0.3)
        ax.legend()
        fig.tight_layout()
        args.curve_out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.curve_out, dpi=110)
        print(f"figure: {args.curve_out}")
    if args.out is not None:
        fig = Figure(figsize=(4.2 * len(runs), 4.2))
        for k, (label, paths) in enumerate(runs.items()):
            ax = fig.add_subplot(1, len(runs), k + 1)
            goals = achieved_goals(paths[0])
            plot_pointmaze(
                ax=ax, points=goals[-args.last :], title=f"{label}: last {args.last:,} achieved goals"
            )
        fig.tight_layout()
        args.out.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.out, dpi=110)
        print(f"figure: {args.out}")


def goal_entropy(goals: np.ndarray, steps: int, generator: torch.Generator) -> float:
    """The reference's achieved-goal entropy of ``goals[:steps]`` (mean of 3 fits), in nats."""
    pool = torch.as_tensor(goals[:steps], dtype=torch.float64)
    values = []
    for _ in range(3):
        kde = KDEDensity(bandwidth=0.1)
        kde.fit(pool[torch.randint(pool.shape[0], (10_000,), generator=generator)])
        values.append(float(kde.entropy(num_samples=500, generator=generator)))
    return float(np.mean(values))


def print_entropy(runs: dict[str, list[Path]], steps: list[int]) -> None:
    generator = torch.Generator().manual_seed(0)
    goals = {label: [achieved_goals(p) for p in paths] for label, paths in runs.items()}
    print("\n| env steps | " + " | ".join(f"{label} entropy, nats (mean; per seed)" for label in runs) + " |")
    print("|---|" + "---|" * len(runs))
    for step in steps:
        row = [f"{step:,}"]
        for label in runs:
            values = [goal_entropy(g, step, generator) for g in goals[label]]
            row.append(f"{np.mean(values):.2f}; {', '.join(f'{v:.2f}' for v in values)}")
        print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()
