"""The appendix D.6 toy and its benchmark script ``benchmarks/toy_entropy_gain.py`` (Figures 14 and 15)."""

import csv
import doctest
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from torchrl_mega.selection.entropy import discrete_entropy, discrete_entropy_gain_scores, toy_conditional

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


def load_script(name: str = "toy_entropy_gain"):
    """A script of benchmarks/ imported as a module."""
    spec = importlib.util.spec_from_file_location(name, BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


toy = load_script()  # the toy MDP and its policies live in the study's script
POLICIES = toy.POLICIES


def q_by_hand(num_goals):
    """D.6's q written out independently: 0.4 / 0.2 / 0.1 kernel, truncated and renormalised."""
    kernel = {0: 0.4, 1: 0.2, -1: 0.2, 2: 0.1, -2: 0.1}
    q = np.zeros((num_goals, num_goals))
    for g in range(num_goals):
        for d, w in kernel.items():
            if 0 <= g + d < num_goals:
                q[g, g + d] = w
        q[g] /= q[g].sum()
    return q


def entropy_np(counts):
    p = np.asarray(counts, dtype=np.float64)
    p = p[p > 0] / p.sum()
    return float(-(p * np.log(p)).sum())


def expected_next_entropy(counts, q):
    """Eq. 9's left-hand side by enumeration: E_{g' ~ q(.|g)} H[buffer + g'] for every g."""
    counts = np.asarray(counts, dtype=np.float64)
    out = np.zeros(len(counts))
    for g in range(len(counts)):
        for g_new in np.flatnonzero(q[g]):
            updated = counts.copy()
            updated[g_new] += 1
            out[g] += q[g, g_new] * entropy_np(updated)
    return out


# Small buffers over 7 goals (n = 3), including ones against the boundaries.
BUFFERS = [
    [0, 0, 0, 1, 0, 0, 0],
    [0, 0, 1, 3, 0, 0, 0],
    [0, 1, 2, 5, 1, 0, 0],
    [3, 1, 0, 0, 0, 0, 0],
    [1, 1, 0, 0, 0, 4, 2],
    [2, 2, 2, 2, 2, 2, 1],
]


@pytest.mark.parametrize("counts", BUFFERS)
def test_eg_choice_is_the_argmax_of_the_exact_eq9_scores(counts):
    q = q_by_hand(len(counts))
    scores = expected_next_entropy(counts, q)
    scores[np.asarray(counts) == 0] = -np.inf  # the behavioural goal comes from the buffer
    expected = int(np.argmax(scores))
    assert np.sum(np.isclose(scores, scores[expected], rtol=0, atol=1e-12)) == 1  # a unique argmax
    batch = torch.tensor([counts] * 32, dtype=torch.float64)
    chosen = toy.select_behaviour_goals(
        "eg", batch, toy_conditional(len(counts)), torch.Generator().manual_seed(0)
    )
    assert chosen.tolist() == [expected] * 32


def test_eg_breaks_mirror_ties_uniformly():
    counts = torch.tensor([[0, 0, 1, 2, 1, 0, 0]] * 4000, dtype=torch.float64)
    q = toy_conditional(7)
    assert toy.behaviour_weights("eg", counts[:1], q).tolist() == [[0, 0, 1, 0, 1, 0, 0]]
    chosen = toy.select_behaviour_goals("eg", counts, q, torch.Generator().manual_seed(0))
    assert set(chosen.tolist()) == {2, 4}
    assert abs(float((chosen == 2).double().mean()) - 0.5) < 0.05  # 4000 draws: std of the share 0.008


def test_the_other_policies_weights_on_a_hand_buffer():
    counts = torch.tensor([[0, 2, 1, 5, 1, 0, 0]], dtype=torch.float64)
    q = toy_conditional(7)
    assert toy.behaviour_weights("achieved", counts, q).tolist() == [[0, 2, 1, 5, 1, 0, 0]]
    assert toy.behaviour_weights("diverse", counts, q).tolist() == [[0, 1, 1, 1, 1, 0, 0]]
    assert toy.behaviour_weights("mega", counts, q).tolist() == [[0, 0, 1, 0, 1, 0, 0]]
    with pytest.raises(ValueError, match="unknown policy"):
        toy.behaviour_weights("skewfit", counts, q)


def test_batched_scores_equal_the_single_buffer_scores():
    counts = torch.tensor(BUFFERS, dtype=torch.float64)
    q = toy_conditional(7)
    batched = toy.batched_entropy_gain_scores(counts, q)
    for row, single in zip(batched, counts, strict=True):
        torch.testing.assert_close(row, discrete_entropy_gain_scores(single, q), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("policy", POLICIES)
def test_simulate_follows_the_toy_dynamics(policy):
    n, iterations, trials = 6, 60, 4
    run = toy.simulate(policy, n, iterations, trials, torch.Generator().manual_seed(1), record_counts=True)
    counts = run.counts.double()
    assert counts.shape == (trials, iterations, 2 * n + 1)
    torch.testing.assert_close(counts.sum(-1), torch.arange(2.0, iterations + 2).expand(trials, -1).double())
    torch.testing.assert_close(run.entropy, discrete_entropy(counts))
    assert torch.equal(run.support, (counts > 0).sum(-1))
    # each iteration adds one goal within 2 of a goal already in the buffer
    previous = torch.cat([torch.zeros(trials, 1, 2 * n + 1, dtype=torch.float64), counts[:, :-1]], 1)
    previous[:, 0, n] = 1.0
    added = (counts - previous).argmax(-1)
    stored = (previous > 0).double().reshape(-1, 1, 2 * n + 1)
    # a goal is reachable if a stored goal lies within 2 of it: a width-5 max-pool, zero-padded (no wrap)
    near = F.max_pool1d(stored, 5, stride=1, padding=2).reshape(previous.shape) > 0
    assert bool(near.gather(-1, added.unsqueeze(-1)).all())
    again = toy.simulate(policy, n, iterations, trials, torch.Generator().manual_seed(1))
    assert torch.equal(again.entropy, run.entropy)


def test_the_toy_examples_run():
    failures, tried = doctest.testmod(toy)
    assert failures == 0 and tried >= 4


def test_script_outputs_and_the_papers_ordering(tmp_path, capsys):
    iterations, trials = 200, 5
    summary = toy.main(["--trials", str(trials), "--iterations", str(iterations), "--out", str(tmp_path)])
    assert "iter to 95% max H" in capsys.readouterr().out
    with (tmp_path / "toy_entropy.csv").open() as f:
        reader = csv.DictReader(f)
        assert reader.fieldnames == [
            "policy",
            "iteration",
            "mean_entropy",
            "std_entropy",
            "mean_support",
            "std_support",
        ]
        rows = list(reader)
    assert len(rows) == len(POLICIES) * iterations
    curves = {}
    for policy in POLICIES:
        mine = [r for r in rows if r["policy"] == policy]
        assert [int(r["iteration"]) for r in mine] == list(range(1, iterations + 1))
        curves[policy] = {k: np.array([float(r[k]) for r in mine]) for k in reader.fieldnames[2:]}
        assert (curves[policy]["std_entropy"] >= 0).all() and (curves[policy]["mean_support"] <= 101).all()
        assert math.isclose(
            summary[policy]["final_mean_entropy"], curves[policy]["mean_entropy"][-1], rel_tol=1e-8
        )
    for name in ("toy_entropy_support.png", "toy_log_prob_heatmaps.png"):
        data = (tmp_path / name).read_bytes()
        assert len(data) > 10_000 and data[:8] == b"\x89PNG\r\n\x1a\n"

    # Figure 14: the oracle fastest, MEGA close behind, then Diverse, then Achieved. Iterations 51..200,
    # where the curves have separated (before ~20 all policies act alike from the single start goal).
    late = slice(50, None)
    h = {p: curves[p]["mean_entropy"][late].mean() for p in POLICIES}
    final_h = {p: curves[p]["mean_entropy"][-1] for p in POLICIES}
    assert h["eg"] >= h["mega"] > h["diverse"] > h["achieved"]
    assert final_h["eg"] >= final_h["mega"] > final_h["diverse"] > final_h["achieved"]
    support = {p: curves[p]["mean_support"][late].mean() for p in POLICIES}
    assert support["eg"] >= support["mega"] > support["achieved"]
    assert (
        curves["eg"]["mean_support"][-1]
        >= curves["mega"]["mean_support"][-1]
        > curves["achieved"]["mean_support"][-1]
    )
