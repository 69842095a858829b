"""Benchmark: the appendix D.6 discrete entropy-gain toy (Figures 14 and 15).

Goal space ``{0 .. 2n}``, the buffer starts as ``{n}``; each iteration a policy picks a behavioural goal
from the buffer and an achieved goal ``g' ~ q(.|g_hat)`` is added (``torchrl_mega.selection.toy``). The
four policies (``achieved``, ``diverse``, ``mega``, ``eg``, the Eq. 9 oracle) run ``--trials`` independent
trials each, batched. Outputs in ``--out``:

* ``toy_entropy.csv``: ``policy,iteration,mean_entropy,std_entropy,mean_support,std_support``, one row
  per policy and iteration ``1 .. --iterations``; entropy in nats of the buffer's empirical distribution,
  support = number of distinct goals in the buffer, mean and std (population, ``ddof=0``) over trials;
* ``toy_entropy_support.png``: entropy and support over iterations, mean +- 1 std (Figure 14);
* ``toy_log_prob_heatmaps.png``: log-probability of each goal in the buffer over iterations in the first
  trial of ``eg`` (top) and ``mega`` (bottom), goals not in the buffer white (Figure 15).

It prints, per policy, the final mean entropy and support and the first iteration at which the mean
entropy reaches 95% of the maximum ``log(2n + 1)``, and the simulation's wall time.

Usage::

    python benchmarks/toy_entropy_gain.py --trials 50 --iterations 1000 --out docs/figures/toy
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from torchrl_mega.selection.toy import POLICIES, ToyRun, simulate  # noqa: E402

CSV_NAME = "toy_entropy.csv"
CURVES_NAME = "toy_entropy_support.png"
HEATMAP_NAME = "toy_log_prob_heatmaps.png"
CSV_COLUMNS = ("policy", "iteration", "mean_entropy", "std_entropy", "mean_support", "std_support")
LABELS = {"achieved": "Achieved", "diverse": "Diverse", "mega": "MEGA (min density)", "eg": "EG (oracle)"}


def run_all(n: int, iterations: int, trials: int, seed: int) -> dict[str, ToyRun]:
    """Simulate every policy; each gets its own generator so its results do not depend on the others."""
    runs = {}
    for k, policy in enumerate(POLICIES):
        generator = torch.Generator().manual_seed(seed * len(POLICIES) + k)
        runs[policy] = simulate(
            policy, n, iterations, trials, generator, record_counts=policy in ("eg", "mega")
        )
    return runs


def curve_stats(run: ToyRun) -> dict[str, np.ndarray]:
    """Mean and population std over trials of the entropy and support curves: ``[iterations]`` each."""
    entropy, support = run.entropy.numpy(), run.support.numpy().astype(np.float64)
    return {
        "mean_entropy": entropy.mean(0),
        "std_entropy": entropy.std(0),
        "mean_support": support.mean(0),
        "std_support": support.std(0),
    }


def write_csv(path: Path, stats: dict[str, dict[str, np.ndarray]]) -> None:
    with path.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(CSV_COLUMNS)
        for policy, s in stats.items():
            for t in range(len(s["mean_entropy"])):
                writer.writerow([policy, t + 1] + [f"{s[c][t]:.10g}" for c in CSV_COLUMNS[2:]])


def plot_curves(path: Path, stats: dict[str, dict[str, np.ndarray]], n: int, trials: int) -> None:
    fig = Figure(figsize=(11, 4), layout="constrained")
    ax_h, ax_s = fig.subplots(1, 2)
    for policy, s in stats.items():
        x = np.arange(1, len(s["mean_entropy"]) + 1)
        for ax, key in ((ax_h, "entropy"), (ax_s, "support")):
            mean, std = s[f"mean_{key}"], s[f"std_{key}"]
            (line,) = ax.plot(x, mean, label=LABELS[policy], lw=1.5)
            ax.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.2, lw=0)
    ax_h.axhline(math.log(2 * n + 1), color="k", ls="--", lw=0.8, label=f"log({2 * n + 1})")
    ax_s.axhline(2 * n + 1, color="k", ls="--", lw=0.8, label=f"{2 * n + 1} goals")
    ax_h.set(xlabel="iteration", ylabel="entropy of the buffer (nats)", title="Empirical entropy")
    ax_s.set(xlabel="iteration", ylabel="distinct goals in the buffer", title="Support size")
    for ax in (ax_h, ax_s):
        ax.legend(loc="lower right", fontsize=8)
        ax.grid(alpha=0.3)
    fig.suptitle(f"D.6 toy, n = {n}: mean +- 1 std over {trials} trials")
    fig.savefig(path, dpi=120)


def plot_heatmaps(path: Path, runs: dict[str, ToyRun], n: int) -> None:
    fig = Figure(figsize=(11, 7), layout="constrained")
    axes = fig.subplots(2, 1)
    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="white")  # goals not in the buffer (log 0)
    iterations = runs["eg"].counts.shape[1]
    vmin = math.log(1.0 / (iterations + 1))  # the smallest mass a stored goal can have
    for ax, policy in zip(axes, ("eg", "mega"), strict=True):
        counts = runs[policy].counts[0].double()  # first trial: [iterations, 2n + 1]
        prob = counts / counts.sum(-1, keepdim=True)
        log_prob = np.ma.masked_where(counts.numpy() == 0, np.log(np.maximum(prob.numpy(), 1e-300)))
        image = ax.imshow(
            log_prob.T,
            origin="lower",
            aspect="auto",
            cmap=cmap,
            vmin=vmin,
            vmax=0.0,
            interpolation="nearest",
            extent=(0.5, iterations + 0.5, -0.5, 2 * n + 0.5),
        )
        ax.set(
            xlabel="iteration", ylabel="goal", title=f"{LABELS[policy]}: log p(goal) in the buffer, trial 1"
        )
        fig.colorbar(image, ax=ax, label="log probability")
    fig.savefig(path, dpi=120)


def first_reaching(mean_entropy: np.ndarray, threshold: float) -> int | None:
    """First iteration (1-based) at which ``mean_entropy >= threshold``, or ``None``."""
    hits = np.flatnonzero(mean_entropy >= threshold)
    return int(hits[0]) + 1 if hits.size else None


def main(argv: list[str] | None = None) -> dict[str, dict[str, float | int | None]]:
    """Run the benchmark; returns, per policy, the summary row (also printed).

    Example:
        >>> import tempfile
        >>> argv = ["--trials", "2", "--iterations", "20", "--n", "5", "--out", tempfile.mkdtemp()]
        >>> summary = main(argv)  # doctest: +SKIP
    """
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--trials", type=int, default=50)
    parser.add_argument("--iterations", type=int, default=1000)
    parser.add_argument("--n", type=int, default=50, help="goal space {0 .. 2n}")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, required=True, help="output directory")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)

    start = time.perf_counter()
    runs = run_all(args.n, args.iterations, args.trials, args.seed)
    sim_s = time.perf_counter() - start
    stats = {policy: curve_stats(run) for policy, run in runs.items()}
    write_csv(args.out / CSV_NAME, stats)
    plot_curves(args.out / CURVES_NAME, stats, args.n, args.trials)
    plot_heatmaps(args.out / HEATMAP_NAME, runs, args.n)
    total_s = time.perf_counter() - start

    max_entropy = math.log(2 * args.n + 1)
    summary = {}
    print(
        f"D.6 toy: n = {args.n} ({2 * args.n + 1} goals), {args.trials} trials x {args.iterations} iterations"
    )
    print(f"max entropy log({2 * args.n + 1}) = {max_entropy:.4f}; 95% = {0.95 * max_entropy:.4f}")
    print(f"{'policy':<10}{'final entropy':>18}{'final support':>18}{'iter to 95% max H':>20}")
    for policy, s in stats.items():
        reach = first_reaching(s["mean_entropy"], 0.95 * max_entropy)
        summary[policy] = {
            "final_mean_entropy": float(s["mean_entropy"][-1]),
            "final_std_entropy": float(s["std_entropy"][-1]),
            "final_mean_support": float(s["mean_support"][-1]),
            "final_std_support": float(s["std_support"][-1]),
            "iteration_to_95pct": reach,
        }
        entropy = f"{s['mean_entropy'][-1]:.3f} +- {s['std_entropy'][-1]:.3f}"
        support = f"{s['mean_support'][-1]:.1f} +- {s['std_support'][-1]:.1f}"
        reach_text = str(reach) if reach is not None else f"> {args.iterations}"
        print(f"{policy:<10}{entropy:>18}{support:>18}{reach_text:>20}")
    print(
        f"simulation {sim_s:.2f} s, with CSV and figures {total_s:.2f} s (1 torch thread); wrote {args.out}"
    )
    return summary


if __name__ == "__main__":
    main()
