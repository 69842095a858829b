"""Benchmark: the appendix D.6 discrete entropy-gain toy (Figures 14 and 15), its model and its figures.

The toy MDP: goal space ``{0 .. 2n}``; the achieved-goal buffer starts as ``{n}``. Each iteration a policy
picks a behavioural goal ``g_hat`` from the buffer, an achieved goal ``g' ~ q(.|g_hat)``
(:func:`~torchrl_mega.selection.entropy.toy_conditional`) is drawn and added to the buffer. The buffer is
held as counts ``[trials, 2n + 1]`` so that every trial advances in one batched step (:func:`simulate`).
Policies (``POLICIES``):

* ``achieved``: ``g_hat`` uniform over buffer entries (``pi ∝ p_ag``);
* ``diverse``: uniform over the buffer's support (``pi ∝ p_ag p_ag^-1``);
* ``mega``: uniform among the goal(s) of minimum empirical mass in the buffer;
* ``eg``: the oracle; the goal(s) of the support of largest Eq. 9 score (exact ``q``, ``eta = 1/|B|``),
  ties broken uniformly at random.

Each policy runs ``--trials`` independent trials, batched. Outputs in ``--out``:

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
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import torch  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from torchrl_mega.selection.entropy import (  # noqa: E402
    discrete_entropy,
    expected_entropy_gain,
    toy_conditional,
)

# -- the toy MDP and its policies ----------------------------------------------------------------------------
POLICIES = ("achieved", "diverse", "mega", "eg")

# Scores of mirror-image goals are equal in exact arithmetic but can differ in the last bits of a float64
# matmul; goals within this relative distance of the best score count as tied.
_TIE_RTOL = 1e-9


def batched_entropy_gain_scores(counts: torch.Tensor, conditional: torch.Tensor) -> torch.Tensor:
    """Eq. 9's score of every behavioural goal, for a batch of buffers.

    The batched form of :func:`~torchrl_mega.selection.entropy.discrete_entropy_gain_scores`, which takes a
    single buffer (it sums ``counts`` over all dimensions).

    Args:
        counts: ``[..., S]`` goal counts of each buffer (``|B|`` = the sum over the last dim, ``> 0``).
        conditional: ``[S_hat, S]``, row ``g`` is ``q(.|g)``.

    Returns:
        ``[..., S_hat]``: ``sum_g' q(g'|g) dH(g')`` with ``p = counts / |B|`` and ``eta = 1 / |B|``.

    Example:
        >>> import torch
        >>> counts = torch.zeros(2, 11, dtype=torch.float64); counts[:, 5] = 3.0; counts[1, 7] = 1.0
        >>> batched_entropy_gain_scores(counts, toy_conditional(11)).shape
        torch.Size([2, 11])
    """
    counts = counts.to(conditional.dtype)
    total = counts.sum(-1, keepdim=True)
    p = (counts / total).unsqueeze(-2)  # [..., 1, S], broadcast against the S_hat rows of q
    return expected_entropy_gain(conditional, p, (1.0 / total).unsqueeze(-1), dim=-1)


def behaviour_weights(policy: str, counts: torch.Tensor, conditional: torch.Tensor) -> torch.Tensor:
    """Unnormalised probabilities ``pi(g_hat)`` of each policy over the goals: ``[..., S]``, zero off-support.

    Args:
        policy: one of ``POLICIES``.
        counts: ``[..., S]`` goal counts of each buffer.
        conditional: ``[S, S]`` ``q(g'|g)`` (used by ``eg`` only).

    Example:
        >>> import torch
        >>> counts = torch.tensor([[0.0, 2.0, 1.0, 0.0, 0.0]], dtype=torch.float64)
        >>> behaviour_weights("mega", counts, toy_conditional(5)).tolist()
        [[0.0, 0.0, 1.0, 0.0, 0.0]]
    """
    counts = counts.to(conditional.dtype)
    support = counts > 0
    if policy == "achieved":
        return counts
    if policy == "diverse":
        return support.to(counts.dtype)
    if policy == "mega":
        masked = torch.where(support, counts, torch.full_like(counts, float("inf")))
        return (support & (masked == masked.amin(-1, keepdim=True))).to(counts.dtype)
    if policy == "eg":
        scores = batched_entropy_gain_scores(counts, conditional)
        masked = torch.where(support, scores, torch.full_like(scores, -float("inf")))
        best = masked.amax(-1, keepdim=True)
        tied = masked >= best - _TIE_RTOL * best.abs()
        return (support & tied).to(counts.dtype)
    raise ValueError(f"unknown policy {policy!r}; expected one of {POLICIES}")


def select_behaviour_goals(
    policy: str, counts: torch.Tensor, conditional: torch.Tensor, generator: torch.Generator | None = None
) -> torch.Tensor:
    """Draw one behavioural goal per buffer from :func:`behaviour_weights`: ``[B]`` goal indices.

    Args:
        policy: one of ``POLICIES``.
        counts: ``[B, S]`` goal counts (each buffer non-empty).
        conditional: ``[S, S]`` ``q(g'|g)``.
        generator: random source for the draw (and for tie-breaking).

    Example:
        >>> import torch
        >>> counts = torch.tensor([[0.0, 0.0, 4.0, 1.0, 0.0]], dtype=torch.float64)
        >>> select_behaviour_goals("mega", counts, toy_conditional(5)).tolist()
        [3]
    """
    weights = behaviour_weights(policy, counts, conditional)
    return torch.multinomial(weights, 1, generator=generator).squeeze(-1)


@dataclass
class ToyRun:
    """Per-iteration statistics of :func:`simulate`.

    Attributes:
        entropy: ``[trials, iterations]`` entropy (nats) of the buffer's empirical distribution after each
            iteration.
        support: ``[trials, iterations]`` number of distinct goals in the buffer after each iteration.
        counts: ``[trials, iterations, 2n + 1]`` buffer counts after each iteration, or ``None`` unless
            ``record_counts``.
    """

    entropy: torch.Tensor
    support: torch.Tensor
    counts: torch.Tensor | None = None


def simulate(
    policy: str,
    n: int = 50,
    iterations: int = 1000,
    trials: int = 1,
    generator: torch.Generator | None = None,
    record_counts: bool = False,
) -> ToyRun:
    """Run the D.6 toy for ``iterations`` steps under ``policy``, all ``trials`` in lockstep.

    Args:
        policy: one of ``POLICIES``.
        n: goal space ``{0 .. 2n}``, the buffer starts as ``{n}``.
        iterations: number of goals added (after iteration ``t`` the buffer holds ``t + 1`` goals).
        trials: independent runs, simulated as one batch.
        generator: random source (behavioural-goal draws, ties and ``g' ~ q``).
        record_counts: also return the buffer counts after every iteration (for Figure 15).

    Returns:
        A :class:`ToyRun`.

    Example:
        >>> import torch
        >>> run = simulate("mega", n=5, iterations=20, trials=3, generator=torch.Generator().manual_seed(0))
        >>> run.entropy.shape, int(run.support.max()) <= 11
        (torch.Size([3, 20]), True)
    """
    if policy not in POLICIES:
        raise ValueError(f"unknown policy {policy!r}; expected one of {POLICIES}")
    num_goals = 2 * n + 1
    q = toy_conditional(num_goals)
    counts = torch.zeros(trials, num_goals, dtype=torch.float64)
    counts[:, n] = 1.0
    rows = torch.arange(trials)
    entropy = torch.empty(trials, iterations, dtype=torch.float64)
    support = torch.empty(trials, iterations, dtype=torch.long)
    history = torch.empty(trials, iterations, num_goals, dtype=torch.int32) if record_counts else None
    for t in range(iterations):
        g_hat = select_behaviour_goals(policy, counts, q, generator)
        g_new = torch.multinomial(q[g_hat], 1, generator=generator).squeeze(-1)
        counts[rows, g_new] += 1.0
        entropy[:, t] = discrete_entropy(counts)
        support[:, t] = (counts > 0).sum(-1)
        if history is not None:
            history[:, t] = counts.to(torch.int32)
    return ToyRun(entropy=entropy, support=support, counts=history)


# -- the study: every policy, CSV, figures -------------------------------------------------------------------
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
