"""MEPSampler: Eqs. 31-32 by hand, trajectory table and features, sampling frequencies, refits, state."""

import numpy as np
import pytest
import torch
from scipy import stats
from tensordict import TensorDict
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_mega.replay import RFAABWriter
from torchrl_mega.replay.mep import MEPSampler, mep_priorities, rank

T = 5


def episode(ag: torch.Tensor) -> TensorDict:
    """One stored episode from its ``len(ag)`` achieved goals g'_0 .. g'_L."""
    length = ag.shape[0] - 1
    done = torch.zeros(length, 1, dtype=torch.bool)
    done[-1] = True
    return TensorDict(
        {"achieved_goal": ag[:-1], "observation": ag[:-1], "next": {"achieved_goal": ag[1:], "done": done}},
        [length],
    )


def buffer(sampler, capacity=1000, batch_size=64):
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(capacity), writer=RFAABWriter(), sampler=sampler, batch_size=batch_size
    )


def typical(n, generator=None):
    """Random walks near the origin; each a different trajectory."""
    return [torch.randn(T + 1, 2, generator=generator).mul(0.1).cumsum(0) for _ in range(n)]


def test_priorities_by_hand():
    q, qbar = mep_priorities(torch.tensor([5.0, 2.0, 9.0, 3.0]))
    # c = 2: shifted [3, 0, 7, 1] / 11; ranks [3, 1, 4, 2] / 10
    assert q.tolist() == pytest.approx([3 / 11, 0.0, 7 / 11, 1 / 11])
    assert qbar.tolist() == pytest.approx([0.3, 0.1, 0.4, 0.2])
    # ties (dense ranks, the reference default) and the all-equal case
    assert mep_priorities(torch.tensor([1.0, 1.0, 2.0]))[1].tolist() == pytest.approx([0.25, 0.25, 0.5])
    assert mep_priorities(torch.tensor([1.0, 1.0, 2.0]), "average")[1].tolist() == pytest.approx(
        [1.5 / 6, 1.5 / 6, 3 / 6]
    )
    q, qbar = mep_priorities(torch.full((4,), 7.0))
    assert q.tolist() == qbar.tolist() == [0.25] * 4


@pytest.mark.parametrize("method", ["dense", "average", "min", "ordinal"])
def test_rank_matches_scipy(method):
    x = torch.randint(0, 6, (200,)).double()
    np.testing.assert_array_equal(rank(x, method).numpy(), stats.rankdata(x.numpy(), method=method))


def test_priorities_come_from_the_mixture_over_concatenated_goals():
    g = torch.Generator().manual_seed(0)
    trajectories = typical(29, g) + [torch.linspace(0, 5, T + 1).unsqueeze(-1).expand(T + 1, 2).clone()]
    rb = buffer(MEPSampler(T, fit_every=1, min_trajectories=10))
    for ag in trajectories:
        rb.extend(episode(ag))
    rb.sample()
    sampler = rb.sampler
    start, length, episode_id = sampler.trajectories(rb.storage)
    assert start.tolist() == list(range(0, 30 * T, T)) and bool((length == T).all())
    # features by hand: [g'_0; ...; g'_T] of each trajectory, in storage order
    by_hand = torch.stack([ag.reshape(-1) for ag in trajectories]).double()
    features = sampler.features(rb.storage, start, length)
    assert torch.allclose(features, by_hand.to(features.dtype), atol=1e-6)
    q, qbar = sampler.priorities()
    nll = -sampler.model.log_prob(by_hand)
    q_hand, qbar_hand = mep_priorities(nll)
    assert torch.allclose(q, q_hand, atol=1e-9) and torch.allclose(qbar, qbar_hand)
    assert sampler.model.n_components == 3 and sampler.model.means.shape == (3, (T + 1) * 2)
    assert float(qbar.sum()) == pytest.approx(1.0) and float(qbar.min()) == pytest.approx(1 / 465)


def test_an_outlying_trajectory_gets_the_top_priority():
    # One Gaussian (with three components a lone outlier can get a component of its own and be likely).
    g = torch.Generator().manual_seed(0)
    outlier = torch.linspace(0, 5, T + 1).unsqueeze(-1).expand(T + 1, 2).clone()
    rb = buffer(MEPSampler(T, n_components=1))
    for ag in typical(100, g) + [outlier]:
        rb.extend(episode(ag))
    rb.sample()
    _, qbar = rb.sampler.priorities()
    # the least likely trajectory has the top rank: 101 / (1 + ... + 101)
    assert int(qbar.argmax()) == 100 and float(qbar[100]) == pytest.approx(101 / (101 * 102 / 2))


def test_sampling_follows_the_priorities_then_steps_uniformly():
    g = torch.Generator().manual_seed(1)
    n = 30_000
    rb = buffer(MEPSampler(T, fit_every=1), batch_size=n)
    for ag in typical(12, g) + [torch.full((T + 1, 2), 4.0) + torch.randn(T + 1, 2, generator=g)]:
        rb.extend(episode(ag))
    batch = rb.sample()
    qbar = rb.sampler.priorities()[1].numpy()
    counts = np.bincount(batch["episode"].squeeze(-1).numpy(), minlength=13)
    assert stats.chisquare(counts, qbar * n).pvalue > 1e-3
    assert stats.chisquare(counts, np.full(13, n / 13)).pvalue < 1e-6  # power: not uniform
    steps = np.bincount(batch["episode_step"].squeeze(-1).numpy(), minlength=T)
    assert stats.chisquare(steps).pvalue > 1e-3 and steps.shape == (T,)


def test_uniform_until_enough_trajectories():
    rb = buffer(MEPSampler(T, min_trajectories=10), batch_size=5000)
    for ag in typical(5):
        rb.extend(episode(ag))
    batch = rb.sample()
    assert rb.sampler.priorities() == (None, None) and rb.sampler.fits == 0
    assert stats.chisquare(np.bincount(batch["index"].numpy(), minlength=25)).pvalue > 1e-3


def test_wrapped_writer_and_short_episodes():
    # capacity 12: A -> 0..4, B -> 5..9, C wraps to 0..4 (A gone), D (3 steps) -> 5..7 overwrites B's head:
    # B's tail at 8, 9 has no first step and is not a trajectory.
    rb = buffer(MEPSampler(T, min_trajectories=2, n_components=1), capacity=12, batch_size=2000)
    a, b, c = typical(3)
    d = torch.arange(8.0).reshape(4, 2)
    for ag in (a, b, c, d):
        rb.extend(episode(ag))
    start, length, episode_id = rb.sampler.trajectories(rb.storage)
    assert start.tolist() == [0, 5] and length.tolist() == [5, 3] and episode_id.tolist() == [2, 3]
    features = rb.sampler.features(rb.storage, start, length)
    # D: g'_0..g'_3 then the final goal repeated up to T + 1 goals
    expected_d = torch.cat([d, d[-1:].expand(2, 2)]).reshape(-1).double()
    assert torch.equal(features[1], expected_d)
    batch = rb.sample()
    assert set(batch["index"].tolist()) <= set(range(8))  # never B's orphaned tail


def test_new_trajectories_are_scored_between_fits():
    g = torch.Generator().manual_seed(2)
    rb = buffer(MEPSampler(T, fit_every=100))
    for ag in typical(15, g):
        rb.extend(episode(ag))
    rb.sample()
    sampler = rb.sampler
    _, first = sampler.priorities()
    nll_before = sampler._scored_nll.clone()
    means = sampler.model.means.clone()
    new = typical(3, g)
    for ag in new:
        rb.extend(episode(ag))
    rb.sample()  # call 2: no refit, the 3 new trajectories are scored with the current mixture
    assert sampler.fits == 1 and torch.equal(sampler.model.means, means)
    assert torch.equal(sampler._scored_nll[:15], nll_before)  # episode ids 0..14 keep their scores
    expected = -sampler.model.log_prob(torch.stack([ag.reshape(-1) for ag in new]).double())
    assert torch.allclose(sampler._scored_nll[15:], expected.double())
    assert sampler.priorities()[1].shape == (18,)


def test_state_round_trip_through_buffer_dumps(tmp_path):
    g = torch.Generator().manual_seed(3)
    rb = buffer(MEPSampler(T, fit_every=100))
    for ag in typical(15, g):
        rb.extend(episode(ag))
    rb.sample()
    rb.dumps(tmp_path / "rb")
    fresh = buffer(MEPSampler(T, fit_every=100))
    fresh.loads(tmp_path / "rb")
    assert fresh.sampler.fits == 1 and fresh.sampler.calls == 1
    for b in (rb, fresh):
        b.sample()  # no refit: cached and restored scores
    assert torch.equal(fresh.sampler.priorities()[1], rb.sampler.priorities()[1])
    assert torch.equal(fresh.sampler.model.means, rb.sampler.model.means)


def test_relabel_hook_fills_the_batch():
    def relabel(storage, index):
        return {"desired_goal": storage._storage.get(("next", "achieved_goal"))[index] + 1}

    rb = buffer(MEPSampler(T, relabel=relabel))
    for ag in typical(12):
        rb.extend(episode(ag))
    batch = rb.sample()
    assert torch.equal(batch["desired_goal"], batch["next", "achieved_goal"] + 1)
