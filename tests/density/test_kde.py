"""KDEDensity against scikit-learn's KernelDensity and a brute-force reference; state, batching, keys."""

import io
import math

import pytest
import torch
from sklearn.neighbors import KernelDensity
from tensordict import TensorDict
from threadpoolctl import threadpool_limits

from torchrl_mega.density import KDEDensity, kde_log_normalizer

torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _one_blas_thread():
    # scikit-learn's NumPy/SciPy BLAS would otherwise use every core of the shared machine.
    with threadpool_limits(1):
        yield


def _data(n: int, dim: int, seed: int) -> torch.Tensor:
    """Clustered, anisotropic, off-centre data (so that z-scoring matters), float64."""
    g = torch.Generator().manual_seed(seed)
    centers = torch.randn(4, dim, generator=g, dtype=torch.float64) * 3.0
    comp = torch.randint(0, 4, (n,), generator=g)
    scale = torch.linspace(0.5, 2.0, dim, dtype=torch.float64)
    return (centers[comp] + torch.randn(n, dim, generator=g, dtype=torch.float64)) * scale + 5.0


def _exact(z: torch.Tensor, zq: torch.Tensor, kernel: str, h: float) -> torch.Tensor:
    """Brute force in float64: exact differences, plain (unfloored) logsumexp."""
    dist = torch.cdist(zq, z, compute_mode="donot_use_mm_for_euclid_dist")
    log_k = -0.5 * (dist / h) ** 2 if kernel == "gaussian" else -dist / h
    return torch.logsumexp(log_k, 1) + kde_log_normalizer(kernel, h, z.shape[1]) - math.log(z.shape[0])


@pytest.mark.parametrize("kernel", ["gaussian", "exponential"])
@pytest.mark.parametrize("dim", [1, 2, 3, 6])
@pytest.mark.parametrize("normalize", [True, False])
@pytest.mark.parametrize("bandwidth", [0.05, 0.1, 0.2, 0.3])
def test_matches_sklearn_score_samples(kernel, dim, normalize, bandwidth):
    x = _data(1000, dim, seed=dim)
    g = torch.Generator().manual_seed(100 + dim)
    queries = torch.cat(
        [
            x[:40],  # buffer points themselves (MEGA's candidates are buffer goals)
            x[40:80] + 0.05 * torch.randn(40, dim, generator=g, dtype=torch.float64),
            _data(80, dim, seed=1000 + dim),  # fresh draws of the same distribution
        ]
    )
    kde = KDEDensity(kernel=kernel, bandwidth=bandwidth, normalize=normalize)
    kde.fit(x)
    ours = kde.log_prob(queries)
    assert ours.shape == (160,) and ours.dtype == torch.float64

    z, zq = kde.normalize_goals(x), kde.normalize_goals(queries)
    if normalize:
        torch.testing.assert_close(z, (x - x.mean(0)) / (x.std(0, correction=0) + 1e-4))
    else:
        assert torch.equal(z, x)
    exact = _exact(z, zq, kernel, bandwidth)
    torch.testing.assert_close(ours, exact, rtol=1e-10, atol=1e-8)

    sk = KernelDensity(kernel=kernel, bandwidth=bandwidth).fit(z.numpy()).score_samples(zq.numpy())
    sk = torch.from_numpy(sk)
    # scikit-learn's tree traversal subtracts density bounds in log space and loses precision where the
    # mean unnormalised kernel value is tiny; compare where it is reliable (always the buffer points).
    log_mean_kernel = exact - kde_log_normalizer(kernel, bandwidth, dim)
    reliable = log_mean_kernel > -20.0
    assert reliable[:80].all()
    assert (ours[reliable] - sk[reliable]).abs().max() < 1e-4


def test_normalizer_integrates_to_one():
    # The exponential kernel's d-dimensional normalisation: integrate one kernel on a fine 2-D grid.
    kde = KDEDensity(kernel="exponential", bandwidth=0.3, normalize=False)
    kde.fit(torch.zeros(1, 2, dtype=torch.float64))
    grid = torch.linspace(-8, 8, 801, dtype=torch.float64)
    xx, yy = torch.meshgrid(grid, grid, indexing="ij")
    dens = kde.log_prob(torch.stack([xx, yy], -1)).exp()
    area = (grid[1] - grid[0]) ** 2
    assert abs(float(dens.sum() * area) - 1.0) < 2e-3


def test_far_queries_floor_is_harmless():
    # Queries far from the data: every kernel term underflows, the per-query max keeps it exact.
    x = _data(500, 3, seed=0)
    kde = KDEDensity(bandwidth=0.05)
    kde.fit(x)
    far = x[:10] + 40.0
    ours = kde.log_prob(far)
    exact = _exact(kde.normalize_goals(x), kde.normalize_goals(far), "gaussian", 0.05)
    assert torch.isfinite(ours).all() and float(ours.max()) < -1e3
    torch.testing.assert_close(ours, exact, rtol=1e-12, atol=0.0)


def test_external_statistics_omega_style():
    ag = _data(800, 3, seed=1)
    dg = _data(300, 3, seed=2) + 1.0
    ag_kde = KDEDensity()
    ag_kde.fit(ag)
    dg_kde = KDEDensity()
    dg_kde.fit(dg, mean=ag_kde.mean, std=ag_kde.std)
    torch.testing.assert_close(dg_kde.mean, ag_kde.mean)
    torch.testing.assert_close(dg_kde.std, ag_kde.std)
    torch.testing.assert_close(dg_kde.samples, (dg - ag_kde.mean) / ag_kde.std)
    q = ag[:50]
    zq = (q - ag_kde.mean) / ag_kde.std
    sk = KernelDensity(kernel="gaussian", bandwidth=0.1).fit(dg_kde.samples.numpy()).score_samples(zq.numpy())
    exact = _exact(dg_kde.samples, zq, "gaussian", 0.1)
    torch.testing.assert_close(dg_kde.log_prob(q), exact, rtol=1e-10, atol=1e-8)
    reliable = exact - kde_log_normalizer("gaussian", 0.1, 3) > -20
    assert reliable.sum() > 10
    assert (dg_kde.log_prob(q)[reliable] - torch.from_numpy(sk)[reliable]).abs().max() < 1e-4
    # The stored statistics are copies, not views of the other model's buffers.
    ag_kde.fit(ag * 2.0)
    assert not torch.allclose(dg_kde.std, ag_kde.std)
    with pytest.raises(ValueError, match="both"):
        dg_kde.fit(dg, mean=ag_kde.mean)


def test_batched_queries_and_chunking():
    x = _data(700, 2, seed=3)
    q = _data(4 * 25, 2, seed=4).reshape(4, 25, 2)
    kde = KDEDensity()
    kde.fit(x)
    out = kde.log_prob(q)
    assert out.shape == (4, 25)
    torch.testing.assert_close(out, kde.log_prob(q.reshape(-1, 2)).reshape(4, 25))
    tiny_chunks = KDEDensity(chunk_elements=1000)  # one query row per chunk
    tiny_chunks.fit(x)
    torch.testing.assert_close(tiny_chunks.log_prob(q), out, rtol=1e-12, atol=1e-12)
    exp_kde = KDEDensity(kernel="exponential", chunk_elements=2000)
    exp_kde.fit(x)
    full = KDEDensity(kernel="exponential")
    full.fit(x)
    torch.testing.assert_close(exp_kde.log_prob(q), full.log_prob(q), rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("kernel", ["gaussian", "exponential"])
def test_float32_close_to_float64(kernel):
    x = _data(5000, 3, seed=5)
    q = torch.cat([x[:100], _data(100, 3, seed=6)])
    k64, k32 = KDEDensity(kernel=kernel), KDEDensity(kernel=kernel)
    k64.fit(x)
    k32.fit(x.float())
    out32 = k32.log_prob(q.float())
    assert out32.dtype == torch.float32 and k32.samples.dtype == torch.float32
    assert (out32.double() - k64.log_prob(q)).abs().max() < 1e-3
    # A float64 query of a float32 fit is computed in float64 and returned as float64.
    assert k32.log_prob(q).dtype == torch.float64


def test_state_dict_round_trip_into_fresh_model():
    x = _data(600, 3, seed=7)
    kde = KDEDensity(kernel="exponential", bandwidth=0.2)
    kde.fit(x)
    q = _data(20, 3, seed=8)
    buffer = io.BytesIO()
    torch.save(kde.state_dict(), buffer)
    buffer.seek(0)
    fresh = KDEDensity(kernel="exponential", bandwidth=0.2)
    assert not fresh.fitted
    fresh.load_state_dict(torch.load(buffer, weights_only=True))
    assert fresh.fitted and fresh.samples.shape == (600, 3) and fresh.samples.dtype == torch.float64
    torch.testing.assert_close(fresh.log_prob(q), kde.log_prob(q), rtol=0, atol=0)
    # Loading into a model fitted on a different number of points and dimension also resizes.
    other = KDEDensity(kernel="exponential", bandwidth=0.2)
    other.fit(torch.randn(50, 2))
    other.load_state_dict(kde.state_dict())
    torch.testing.assert_close(other.log_prob(q), kde.log_prob(q), rtol=0, atol=0)
    # An unfitted state also loads (and leaves the model unfitted).
    other.load_state_dict(KDEDensity().state_dict())
    assert not other.fitted


def test_refit_changes_statistics_and_sample():
    kde = KDEDensity()
    x1 = _data(400, 2, seed=9)
    kde.fit(x1)
    mean1, std1, q = kde.mean.clone(), kde.std.clone(), x1[:5]
    before = kde.log_prob(q)
    x2 = x1[:300] * 3.0 - 7.0
    metrics = kde.fit(x2)
    assert metrics == {"n_samples": 300.0}
    assert kde.samples.shape == (300, 2)
    torch.testing.assert_close(kde.mean, x1[:300].mean(0) * 3.0 - 7.0)
    assert (kde.mean - mean1).abs().min() > 1.0
    assert (kde.std - std1).abs().min() > 0.1
    assert not torch.allclose(kde.log_prob(q), before)


def test_unfitted_and_shape_errors():
    kde = KDEDensity()
    with pytest.raises(RuntimeError, match="before the model was fitted"):
        kde.log_prob(torch.zeros(3, 2))
    with pytest.raises(RuntimeError, match="before the model was fitted"):
        kde(TensorDict(achieved_goal=torch.zeros(3, 2), batch_size=[3]))
    kde.fit(torch.randn(100, 2))
    with pytest.raises(ValueError, match="2-dimensional"):
        kde.log_prob(torch.zeros(3, 3))
    with pytest.raises(ValueError, match=r"\[N, D\]"):
        kde.fit(torch.randn(10))
    with pytest.raises(ValueError, match="kernel"):
        KDEDensity(kernel="tophat")


def test_tensordict_forward_and_entropy():
    x = _data(500, 3, seed=10)
    kde = KDEDensity(in_keys=[("next", "achieved_goal")], out_keys=["ag_log_density"])
    kde.fit(x)
    td = TensorDict({("next", "achieved_goal"): x[:8].reshape(2, 4, 3)}, batch_size=[2, 4])
    out = kde(td)
    assert out is td
    torch.testing.assert_close(td["ag_log_density"], kde.log_prob(x[:8]).reshape(2, 4))
    assert kde.in_keys == [("next", "achieved_goal")] and kde.out_keys == ["ag_log_density"]
    bare = KDEDensity(in_keys=("next", "achieved_goal"), out_keys="ag_log_density")  # one nested key
    assert bare.in_keys == kde.in_keys and bare.out_keys == kde.out_keys
    with pytest.raises(ValueError, match="one entry"):
        KDEDensity(in_keys=["achieved_goal", "desired_goal"])
    entropy = kde.entropy(x[:200])
    assert entropy.ndim == 0
    # in goal units: the z-scored log-density plus the log-std of the normalisation
    torch.testing.assert_close(entropy, -kde.log_prob(x[:200]).mean() + kde.std.log().sum())
    # In raw coordinates a wider Gaussian has the larger entropy estimate, close to the true values
    # (2-D: 1 + log(2 pi) + 2 log sigma), the KDE's smoothing adding a little.
    g = torch.Generator().manual_seed(13)
    estimates = []
    for sigma in (0.3, 3.0):
        model = KDEDensity(normalize=False, bandwidth=0.1 * sigma)
        model.fit(torch.randn(4000, 2, generator=g, dtype=torch.float64) * sigma)
        estimate = float(model.entropy(torch.randn(1000, 2, generator=g, dtype=torch.float64) * sigma))
        true = 1.0 + math.log(2 * math.pi) + 2 * math.log(sigma)
        assert abs(estimate - true) < 0.15
        estimates.append(estimate)
    assert estimates[0] < estimates[1]


def test_device_and_dtype_conversion():
    kde = KDEDensity()
    kde.fit(_data(300, 2, seed=11).float())
    q = _data(10, 2, seed=12).float()
    ref = kde.log_prob(q.double())
    kde.double()
    assert kde.samples.dtype == torch.float64
    torch.testing.assert_close(kde.log_prob(q.double()), ref, rtol=1e-12, atol=1e-12)
    if torch.cuda.is_available():
        kde.to("cuda")
        out = kde.log_prob(q.double().cuda())
        assert out.device.type == "cuda"
        torch.testing.assert_close(out.cpu(), ref, rtol=1e-9, atol=1e-9)


def test_entropy_in_goal_units_from_the_kdes_own_samples():
    # The reference's metric: 500 draws from the fitted KDE itself, -mean log p + sum log std. Uniform goals
    # on [0, 1]^2 and on [0, 10]^2 give log(1) and log(100) (plus the kernel's smoothing), not one value.
    g = torch.Generator().manual_seed(3)
    values = []
    for side in (1.0, 10.0):
        kde = KDEDensity(bandwidth=0.1)
        kde.fit(torch.rand(10_000, 2, generator=g, dtype=torch.float64) * side)
        values.append(float(kde.entropy(num_samples=2000, generator=g)))
        assert abs(values[-1] - 2 * math.log(side)) < 0.15
    assert values[1] - values[0] == pytest.approx(2 * math.log(10.0), abs=0.1)


@pytest.mark.parametrize("kernel", ["gaussian", "exponential"])
def test_samples_follow_the_kde(kernel):
    # draws from one fitted point spread like the kernel: Gaussian std h, exponential mean radius D h
    kde = KDEDensity(kernel=kernel, bandwidth=0.2, normalize=False)
    kde.fit(torch.zeros(1, 3, dtype=torch.float64))
    draws = kde.sample(50_000, generator=torch.Generator().manual_seed(0))
    assert draws.shape == (50_000, 3)
    if kernel == "gaussian":
        torch.testing.assert_close(
            draws.std(0), torch.full((3,), 0.2, dtype=torch.float64), atol=5e-3, rtol=0
        )
    else:
        assert float(draws.norm(dim=1).mean()) == pytest.approx(3 * 0.2, abs=5e-3)
    # their -mean log p is the kernel's own entropy (Gaussian: D/2 log(2 pi e h^2))
    if kernel == "gaussian":
        true = 1.5 * math.log(2 * math.pi * math.e * 0.04)
        assert float(kde.entropy(draws)) == pytest.approx(true, abs=0.02)
