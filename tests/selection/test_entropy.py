"""Eq. 9 exactly on the appendix D.6 toy: scores against brute-force entropies of the updated buffer."""

import math

import mpmath
import numpy as np
import pytest
import torch

from torchrl_mega.selection.entropy import (
    discrete_entropy,
    discrete_entropy_gain_scores,
    entropy_gain,
    expected_entropy_gain,
    next_step_entropy,
    toy_conditional,
)

COUNTS = [0, 0, 1, 3, 5, 2, 0, 1, 0, 0, 0]  # a buffer of 12 goals over the toy's 11 (n = 5)


def entropy_np(counts):
    p = np.asarray(counts, dtype=np.float64)
    p = p[p > 0] / p.sum()
    return float(-(p * np.log(p)).sum())


def brute_force(counts, q):
    """For each behavioural goal: E_{g'~q} of (the entropy after adding g') and of Eq. 9's dH(g'), from
    the entropy of every updated buffer, not from the closed form."""
    counts = np.asarray(counts, dtype=np.float64)
    total = counts.sum()
    eta = 1.0 / total
    h0 = entropy_np(counts)
    next_h = np.zeros(len(q))
    gain = np.zeros(len(q))
    for g in range(len(q)):
        for g_new in range(len(counts)):
            if q[g][g_new] == 0:
                continue
            added = counts.copy()
            added[g_new] += 1
            h1 = entropy_np(added)
            next_h[g] += q[g][g_new] * h1
            # H(p') = (H(p) + dH) / (1 + eta) + log(1 + eta)  =>  dH = (1 + eta)(H(p') - log(1 + eta)) - H(p)
            gain[g] += q[g][g_new] * ((1 + eta) * (h1 - math.log1p(eta)) - h0)
    return next_h, gain


def test_toy_conditional():
    q = toy_conditional(11)
    assert torch.allclose(q.sum(1), torch.ones(11, dtype=torch.float64))
    assert q[5, 3:8].tolist() == pytest.approx([0.1, 0.2, 0.4, 0.2, 0.1])
    assert q[0, :3].tolist() == pytest.approx([0.4 / 0.7, 0.2 / 0.7, 0.1 / 0.7])  # truncated, renormalised
    assert q[1, :4].tolist() == pytest.approx([0.2 / 0.9, 0.4 / 0.9, 0.2 / 0.9, 0.1 / 0.9])
    assert q[10, 8:].tolist() == pytest.approx([0.1 / 0.7, 0.2 / 0.7, 0.4 / 0.7])


def test_scores_equal_the_exact_eq9_values():
    q = toy_conditional(11)
    counts = torch.tensor(COUNTS, dtype=torch.float64)
    scores = discrete_entropy_gain_scores(counts, q)
    next_h, gain = brute_force(COUNTS, q.numpy())
    np.testing.assert_allclose(scores.numpy(), gain, rtol=0, atol=1e-13)
    # and directly from Eq. 9's definition of dH (p log p - (p + eta) log(p + eta), 0 log 0 = 0)
    p = np.asarray(COUNTS, dtype=np.float64) / 12
    xlogx = np.where(p > 0, p * np.log(np.where(p > 0, p, 1)), 0.0)
    dh = xlogx - (p + 1 / 12) * np.log(p + 1 / 12)
    np.testing.assert_allclose(scores.numpy(), q.numpy() @ dh, rtol=0, atol=1e-15)
    # the expected next-step entropy follows, and Eq. 9's argmax maximises it
    np.testing.assert_allclose(next_step_entropy(counts, q).numpy(), next_h, rtol=0, atol=1e-13)
    assert int(scores.argmax()) == int(np.argmax(next_h))


def test_the_oracle_prefers_the_frontier_and_mega_the_rarest():
    q = toy_conditional(11)
    counts = torch.tensor(COUNTS, dtype=torch.float64)
    scores = discrete_entropy_gain_scores(counts, q)
    stored = counts > 0
    best = int(torch.where(stored, scores, torch.tensor(-math.inf, dtype=torch.float64)).argmax())
    # of the stored goals {2, 3, 4, 5, 7}, goal 7 (count 1, next to unseen 6, 8, 9) gains most
    assert best == 7
    # goal 2 is as rare, but 4 and 3 (counts 5, 3) lie within its reach: it gains less
    assert scores[7] > scores[2] > scores[4]


def test_entropy_gain_is_precise_for_large_buffers():
    mpmath.mp.dps = 50
    for p, eta in [(0.3, 1e-7), (1e-3, 1e-9), (0.5, 1e-12)]:
        exact = mpmath.mpf(p) * mpmath.log(p) - (mpmath.mpf(p) + eta) * mpmath.log(mpmath.mpf(p) + eta)
        got = float(entropy_gain(torch.tensor(p, dtype=torch.float64), eta))
        assert got == pytest.approx(float(exact), rel=1e-12)
    zero = entropy_gain(torch.zeros(2, dtype=torch.float64), 0.25)
    assert torch.allclose(zero, torch.full((2,), -0.25 * math.log(0.25), dtype=torch.float64))


def test_expected_entropy_gain_and_entropy_helpers():
    q = torch.tensor([[0.5, 0.5, 0.0]], dtype=torch.float64)
    p = torch.tensor([[0.25, 0.0, 0.75]], dtype=torch.float64)
    eta = 0.1
    expected = 0.5 * (0.25 * math.log(0.25) - 0.35 * math.log(0.35)) + 0.5 * (-0.1 * math.log(0.1))
    assert float(expected_entropy_gain(q, p, eta)) == pytest.approx(expected, rel=1e-14)
    assert float(discrete_entropy(torch.tensor([1.0, 1.0, 0.0]))) == pytest.approx(math.log(2))


def test_the_package_exports_the_entropy_gain_function_not_the_submodule():
    # the submodule selection/entropy_gain.py (EntropyGainSelector) shares the function's name
    from torchrl_mega.selection import entropy_gain as exported
    from torchrl_mega.selection.entropy import entropy_gain

    assert exported is entropy_gain and callable(exported)
