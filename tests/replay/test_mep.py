"""MEPSampler against the reference: sklearn's Dirichlet-process mixture on the T x G next achieved goals,
rank priorities, refits per 5,000 env steps; trajectory table, sampling frequencies, state."""

import numpy as np
import pytest
import torch
from scipy import stats
from sklearn.mixture import BayesianGaussianMixture
from tensordict import TensorDict
from threadpoolctl import threadpool_limits
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_mega.replay import RFAABWriter
from torchrl_mega.replay.mep import MEPSampler, mep_priorities, rank

T = 5


@pytest.fixture(autouse=True)
def _one_blas_thread():
    # scikit-learn's BLAS would otherwise use every core of the shared machine.
    with threadpool_limits(1):
        yield


def episode(ag: torch.Tensor, done_at_end: bool = True) -> TensorDict:
    """One stored episode from its ``len(ag)`` achieved goals g'_0 .. g'_L."""
    length = ag.shape[0] - 1
    done = torch.zeros(length, 1, dtype=torch.bool)
    done[-1] = done_at_end
    return TensorDict(
        {
            "achieved_goal": ag[:-1],
            "observation": ag[:-1],
            "next": {"achieved_goal": ag[1:], "observation": ag[1:], "done": done},
        },
        [length],
    )


def buffer(sampler, capacity=1000, batch_size=64):
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(capacity), writer=RFAABWriter(), sampler=sampler, batch_size=batch_size
    )


def typical(n, generator=None):
    """Random walks near the origin; each a different trajectory."""
    return [torch.randn(T + 1, 2, generator=generator).mul(0.1).cumsum(0) for _ in range(n)]


def filled(trajectories, batch_size=64, **kwargs):
    """A buffer of ``trajectories``, fitted at the first sample (``fit_every``: the env steps stored)."""
    rb = buffer(MEPSampler(T, fit_every=T * len(trajectories), **kwargs), batch_size=batch_size)
    for ag in trajectories:
        rb.extend(episode(ag))
    return rb


def next_goals(trajectories):
    """The reference's features by hand: the T achieved goals of the next states, concatenated."""
    return torch.stack([ag[1:].reshape(-1) for ag in trajectories]).double()


def test_priorities_by_hand():
    # dense ranks [3, 1, 4, 2]; weights (rank - 1) ** (1 / 1.01): the least surprising one is never replayed
    weights = torch.tensor([2.0, 0.0, 3.0, 1.0], dtype=torch.float64) ** (1 / 1.01)
    p = mep_priorities(torch.tensor([0.3, 0.0, 0.6, 0.1]))
    torch.testing.assert_close(p, weights / weights.sum())
    assert mep_priorities(torch.tensor([0.3, 0.0, 0.6, 0.1]), temperature=0.99).tolist() == pytest.approx(
        [2 / 6, 0.0, 3 / 6, 1 / 6]
    )
    # ties: dense ranks (the reference's) or average ranks
    assert mep_priorities(torch.tensor([1.0, 1.0, 2.0])).tolist() == pytest.approx([0.0, 0.0, 1.0])
    average = torch.tensor([0.5, 0.5, 2.0], dtype=torch.float64) ** (1 / 1.01)
    ties = torch.tensor([1.0, 1.0, 2.0])
    torch.testing.assert_close(mep_priorities(ties, "average"), average / average.sum())
    assert mep_priorities(torch.full((4,), 7.0)) is None  # all equal: no priorities (uniform)


@pytest.mark.parametrize("method", ["dense", "average", "min", "ordinal"])
def test_rank_matches_scipy(method):
    x = torch.randint(0, 6, (200,)).double()
    np.testing.assert_array_equal(rank(x, method).numpy(), stats.rankdata(x.numpy(), method=method))


def test_defaults_are_the_references():
    sampler = MEPSampler(50)
    assert sampler.fit_every == 5_000 and sampler.fit_trajectories is None
    assert sampler.n_components == 3 and sampler.weight_concentration_prior_type == "dirichlet_distribution"
    assert sampler.rank_method == "dense" and sampler.temperature == 1.0


def test_the_mixture_is_sklearns_dirichlet_distribution_mixture_on_the_next_achieved_goals():
    g = torch.Generator().manual_seed(0)
    trajectories = typical(29, g) + [torch.linspace(0, 5, T + 1).unsqueeze(-1).expand(T + 1, 2).clone()]
    rb = filled(trajectories)
    torch.manual_seed(5)
    rb.sample()
    sampler = rb.sampler
    start, length, _ = sampler.trajectories(rb.storage)
    assert start.tolist() == list(range(0, 30 * T, T)) and bool((length == T).all())
    by_hand = next_goals(trajectories)  # T x G: g'_1 .. g'_T, not the start goal
    features = sampler.features(rb.storage, start, length)
    assert features.shape == (30, T * 2) and torch.allclose(features, by_hand, atol=1e-6)
    model = sampler.model
    assert isinstance(model, BayesianGaussianMixture) and model.n_components == 3
    assert model.weight_concentration_prior_type == "dirichlet_distribution" and model.means_.shape == (
        3,
        T * 2,
    )
    # The same estimator fitted on all 30 trajectories (its random state is drawn from torch's generator).
    torch.manual_seed(5)
    seed = int(torch.randint(2**31 - 1, ()))
    reference = BayesianGaussianMixture(
        n_components=3, weight_concentration_prior_type="dirichlet_distribution", random_state=seed
    ).fit(features.numpy())
    nll = -reference.score_samples(by_hand.numpy())
    np.testing.assert_allclose(-model.score_samples(by_hand.numpy()), nll, rtol=1e-10)
    # Eq. 31 then the reference's rank weights
    q, p = sampler.priorities()
    q_hand = (nll - nll.min()) / (nll - nll.min()).sum()
    np.testing.assert_allclose(q.numpy(), q_hand, rtol=1e-9, atol=1e-12)
    weights = (stats.rankdata(q_hand, method="dense") - 1) ** (1 / 1.01)
    np.testing.assert_allclose(p.numpy(), weights / weights.sum(), rtol=1e-9, atol=1e-12)
    assert float(p[int(np.argmin(nll))]) == 0.0 and int(p.argmax()) == int(np.argmax(nll))


def test_refits_once_per_5000_env_steps():
    g = torch.Generator().manual_seed(1)
    rb = buffer(MEPSampler(T), capacity=20_000)

    def steps(n_episodes, done=True):
        """``n_episodes`` parallel envs for ``T`` steps: ``n_episodes * T`` env steps in one batch."""
        ag = torch.randn(n_episodes, T + 1, 2, generator=g).mul(0.1).cumsum(1)
        return torch.stack([episode(a, done_at_end=done) for a in ag])

    for _ in range(9):
        rb.extend(steps(100))  # 4,500 env steps, 900 episodes stored
    rb.sample()
    assert rb.sampler.env_steps == 4_500 and rb.sampler.fits == 0 and rb.sampler.priorities() == (None, None)
    rb.extend(steps(100, done=False))  # unfinished episodes: env steps too, though not stored yet
    assert rb.sampler.env_steps == 5_000 and len(rb) == 4_500
    for _ in range(10):
        rb.sample()
    assert rb.sampler.fits == 1 and rb.sampler.priorities()[1] is not None
    for _ in range(2):
        rb.extend(steps(100))  # 6,000: same period, no refit
    rb.sample()
    assert rb.sampler.fits == 1
    for _ in range(8):
        rb.extend(steps(100))  # 10,000
    rb.sample()
    rb.sample()
    assert rb.sampler.fits == 2 and rb.sampler.env_steps == 10_000


def test_an_outlying_trajectory_gets_the_top_priority():
    g = torch.Generator().manual_seed(0)
    outlier = torch.linspace(0, 5, T + 1).unsqueeze(-1).expand(T + 1, 2).clone()
    # One component (with three, a lone outlier can get a component of its own and be likely).
    rb = filled(typical(100, g) + [outlier], n_components=1)
    rb.sample()
    q, p = rb.sampler.priorities()
    assert int(q.argmax()) == 100 and int(p.argmax()) == 100
    # dense ranks of distinct surprises: the outlier's weight is 100 ** (1 / 1.01) of sum_k k ** (1 / 1.01)
    total = (torch.arange(101, dtype=torch.float64) ** (1 / 1.01)).sum()
    assert float(p[100]) == pytest.approx(float(100 ** (1 / 1.01) / total))


def test_sampling_follows_the_priorities_then_steps_uniformly():
    g = torch.Generator().manual_seed(1)
    n = 30_000
    trajectories = typical(12, g) + [torch.full((T + 1, 2), 4.0) + torch.randn(T + 1, 2, generator=g)]
    rb = filled(trajectories, batch_size=n)
    batch = rb.sample()
    p = rb.sampler.priorities()[1].numpy()
    counts = np.bincount(batch["episode"].squeeze(-1).numpy(), minlength=13)
    assert counts[p == 0].sum() == 0  # never the least surprising trajectory
    assert stats.chisquare(counts[p > 0], p[p > 0] * n).pvalue > 1e-3
    steps = np.bincount(batch["episode_step"].squeeze(-1).numpy(), minlength=T)
    assert stats.chisquare(steps).pvalue > 1e-3 and steps.shape == (T,)


def test_uniform_until_the_first_fit():
    rb = buffer(MEPSampler(T), batch_size=5000)
    for ag in typical(5):
        rb.extend(episode(ag))
    batch = rb.sample()
    assert rb.sampler.priorities() == (None, None) and rb.sampler.fits == 0
    assert stats.chisquare(np.bincount(batch["index"].numpy(), minlength=25)).pvalue > 1e-3


def test_wrapped_writer_and_short_episodes():
    # capacity 12: A -> 0..4, B -> 5..9, C wraps to 0..4 (A gone), D (3 steps) -> 5..7 overwrites B's head:
    # B's tail at 8, 9 has no first step and is not a trajectory.
    rb = buffer(MEPSampler(T, fit_every=18, n_components=2, min_trajectories=2), capacity=12, batch_size=2000)
    a, b, c = typical(3)
    d = torch.arange(8.0).reshape(4, 2)
    for ag in (a, b, c, d):
        rb.extend(episode(ag))
    start, length, episode_id = rb.sampler.trajectories(rb.storage)
    assert start.tolist() == [0, 5] and length.tolist() == [5, 3] and episode_id.tolist() == [2, 3]
    features = rb.sampler.features(rb.storage, start, length)
    # D: its next achieved goals g'_1..g'_3, then the final one repeated up to T goals
    expected_d = torch.cat([d[1:], d[-1:].expand(2, 2)]).reshape(-1).double()
    assert torch.equal(features[1], expected_d)
    batch = rb.sample()
    assert rb.sampler.fits == 1
    assert set(batch["index"].tolist()) <= set(range(8))  # never B's orphaned tail


def test_new_trajectories_are_scored_between_fits_with_the_fits_shift_and_scale():
    g = torch.Generator().manual_seed(2)
    rb = filled(typical(15, g))
    rb.sample()
    sampler = rb.sampler
    q_before = sampler._scored_q.clone()
    # a trajectory at the main component's mean is likelier than any fitted one: its surprise clips to 0
    mode = torch.from_numpy(sampler.model.means_[sampler.model.weights_.argmax()]).float().reshape(T, 2)
    new = [*typical(2, g), torch.cat([torch.zeros(1, 2), mode])]
    for ag in new:
        rb.extend(episode(ag))
    rb.sample()  # 90 env steps: no refit, the new trajectories are scored with the current mixture
    assert sampler.fits == 1
    assert torch.equal(sampler._scored_q[:15], q_before)  # episode ids 0..14 keep their surprises
    nll = torch.from_numpy(-sampler.model.score_samples(next_goals(new).numpy()))
    expected = (nll - sampler._offset).clamp_min(0) / sampler._scale
    torch.testing.assert_close(sampler._scored_q[15:], expected)
    assert float(sampler._scored_q[17]) == 0.0 and float(sampler.priorities()[1][17]) == 0.0
    assert sampler.priorities()[1].shape == (18,)


def test_state_round_trip_through_buffer_dumps(tmp_path):
    g = torch.Generator().manual_seed(3)
    rb = filled(typical(15, g))
    rb.sample()
    rb.dumps(tmp_path / "rb")
    fresh = buffer(MEPSampler(T, fit_every=T * 15))
    fresh.loads(tmp_path / "rb")
    assert fresh.sampler.fits == 1 and fresh.sampler.calls == 1 and fresh.sampler.env_steps == 75
    for b in (rb, fresh):
        b.sample()  # no refit: cached and restored surprises
    assert torch.equal(fresh.sampler.priorities()[1], rb.sampler.priorities()[1])
    np.testing.assert_array_equal(fresh.sampler.model.means_, rb.sampler.model.means_)
    for b in (rb, fresh):  # the cadence goes on where it was
        for ag in typical(15, torch.Generator().manual_seed(4)):
            b.extend(episode(ag))
        b.sample()
        assert b.sampler.fits == 2


def test_relabel_hook_fills_the_batch():
    def relabel(storage, index):
        return {"desired_goal": storage._storage.get(("next", "achieved_goal"))[index] + 1}

    with pytest.warns(DeprecationWarning, match="RFAABSampler"):  # deprecated: relabeling composes on top
        rb = filled(typical(12), relabel=relabel)
    batch = rb.sample()
    assert rb.sampler.fits == 1
    assert torch.equal(batch["desired_goal"], batch["next", "achieved_goal"] + 1)
