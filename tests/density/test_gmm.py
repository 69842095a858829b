"""GaussianMixtureDensity against scikit-learn's GaussianMixture; recovery of separated clusters; state."""

import io
import math

import numpy as np
import pytest
import torch
from sklearn.mixture import GaussianMixture
from tensordict import TensorDict
from threadpoolctl import threadpool_limits

from torchrl_mega.density import GaussianMixtureDensity

torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _one_blas_thread():
    # scikit-learn's NumPy/SciPy BLAS would otherwise use every core of the shared machine.
    with threadpool_limits(1):
        yield


def _mixture_data(n_per: int, dim: int, seed: int, spread: float = 2.0) -> tuple[torch.Tensor, torch.Tensor]:
    """Three overlapping anisotropic clusters (float64) and their centres."""
    g = torch.Generator().manual_seed(seed)
    centers = torch.randn(3, dim, generator=g, dtype=torch.float64) * spread
    parts = []
    for c in centers:
        mix = torch.randn(dim, dim, generator=g, dtype=torch.float64) / math.sqrt(dim)
        parts.append(c + torch.randn(n_per, dim, generator=g, dtype=torch.float64) @ mix)
    return torch.cat(parts), centers


@pytest.mark.parametrize("covariance_type", ["full", "diag"])
@pytest.mark.parametrize("tol", [1e-3, 1e-8])
def test_matches_sklearn_from_the_same_initial_parameters(covariance_type, tol):
    x, _ = _mixture_data(200, 4, seed=0)
    g = torch.Generator().manual_seed(1)
    weights0 = torch.tensor([0.2, 0.3, 0.5], dtype=torch.float64)
    means0 = x[torch.randperm(x.shape[0], generator=g)[:3]].clone()
    if covariance_type == "full":
        precisions0 = (
            torch.eye(4, dtype=torch.float64).repeat(3, 1, 1) * torch.tensor([0.5, 1.0, 2.0])[:, None, None]
        )
    else:
        precisions0 = torch.ones(3, 4, dtype=torch.float64)
    ours = GaussianMixtureDensity(3, covariance_type=covariance_type, tol=tol, max_iter=500)
    metrics = ours.fit(x, weights_init=weights0, means_init=means0, precisions_init=precisions0)
    sk = GaussianMixture(
        3,
        covariance_type=covariance_type,
        tol=tol,
        max_iter=500,
        weights_init=weights0.numpy(),
        means_init=means0.numpy(),
        precisions_init=precisions0.numpy(),
    ).fit(x.numpy())
    assert metrics["converged"] == 1.0 and sk.converged_
    assert metrics["n_iter"] == sk.n_iter_
    assert abs(metrics["lower_bound"] - sk.lower_bound_) < 1e-9
    torch.testing.assert_close(ours.means, torch.from_numpy(sk.means_), rtol=1e-8, atol=1e-8)
    torch.testing.assert_close(ours.weights, torch.from_numpy(sk.weights_), rtol=1e-8, atol=1e-8)
    torch.testing.assert_close(ours.covariances, torch.from_numpy(sk.covariances_), rtol=1e-8, atol=1e-8)
    queries = torch.cat([x[::7], x[:20] * 3.0])
    torch.testing.assert_close(
        ours.log_prob(queries), torch.from_numpy(sk.score_samples(queries.numpy())), rtol=1e-8, atol=1e-8
    )


def test_matches_sklearn_in_mep_dimensions():
    # MEP: trajectories of 50 achieved goals of dimension 3 concatenated, D = 150.
    x, _ = _mixture_data(300, 150, seed=2, spread=1.0)
    g = torch.Generator().manual_seed(3)
    means0 = x[torch.randperm(x.shape[0], generator=g)[:3]].clone()
    weights0 = torch.full((3,), 1 / 3, dtype=torch.float64)
    precisions0 = torch.eye(150, dtype=torch.float64).repeat(3, 1, 1)
    ours = GaussianMixtureDensity(3)
    metrics = ours.fit(x, weights_init=weights0, means_init=means0, precisions_init=precisions0)
    sk = GaussianMixture(
        3, weights_init=weights0.numpy(), means_init=means0.numpy(), precisions_init=precisions0.numpy()
    ).fit(x.numpy())
    assert metrics["n_iter"] == sk.n_iter_
    assert abs(metrics["lower_bound"] - sk.lower_bound_) < 1e-6
    np.testing.assert_allclose(ours.log_prob(x).numpy(), sk.score_samples(x.numpy()), rtol=1e-7, atol=1e-6)


# ("random" responsibilities start every component near the global mean; like scikit-learn's, EM then
# stops at that saddle on well-separated clusters, so only the k-means initialisations must recover them.)
@pytest.mark.parametrize("init_params", ["kmeans", "k-means++"])
def test_recovers_well_separated_clusters(init_params):
    g = torch.Generator().manual_seed(4)
    centers = torch.tensor([[-10.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 15.0, 5.0]], dtype=torch.float64)
    labels = torch.randint(0, 3, (900,), generator=g)
    x = centers[labels] + 0.5 * torch.randn(900, 3, generator=g, dtype=torch.float64)
    gmm = GaussianMixtureDensity(
        3, init_params=init_params, max_iter=300, generator=torch.Generator().manual_seed(5)
    )
    metrics = gmm.fit(x)
    assert metrics["converged"] == 1.0
    # Match fitted means to true centres (each true centre has exactly one fitted mean close to it).
    dist = torch.cdist(centers, gmm.means)
    assert torch.equal(dist.argmin(1).sort().values, torch.arange(3))
    assert float(dist.min(1).values.max()) < 0.2
    counts = torch.bincount(labels, minlength=3).double() / 900
    torch.testing.assert_close(gmm.weights[dist.argmin(1)], counts, rtol=0, atol=0.02)
    # Each component's covariance is close to 0.25 I.
    torch.testing.assert_close(
        gmm.covariances, 0.25 * torch.eye(3, dtype=torch.float64).expand(3, 3, 3), rtol=0, atol=0.08
    )
    # log_prob is the mixture log-density: check one point by hand.
    point = x[:1]
    manual = torch.logsumexp(
        torch.stack(
            [
                torch.distributions.MultivariateNormal(gmm.means[k], gmm.covariances[k]).log_prob(point[0])
                + gmm.weights[k].log()
                for k in range(3)
            ]
        ),
        0,
    )
    torch.testing.assert_close(gmm.log_prob(point)[0], manual, rtol=1e-10, atol=1e-10)


def test_generator_makes_fits_reproducible():
    x, _ = _mixture_data(150, 5, seed=6)
    fits = []
    for seed in (7, 7, 8):
        gmm = GaussianMixtureDensity(3, init_params="random")
        gmm.fit(x, generator=torch.Generator().manual_seed(seed))
        fits.append(gmm.means.clone())
    torch.testing.assert_close(fits[0], fits[1], rtol=0, atol=0)
    assert not torch.allclose(fits[0], fits[2])


def test_state_dict_round_trip_and_errors():
    x, _ = _mixture_data(100, 6, seed=9)
    gmm = GaussianMixtureDensity(3, generator=torch.Generator().manual_seed(0), out_keys=["traj_log_prob"])
    with pytest.raises(RuntimeError, match="fitted"):
        gmm.log_prob(x)
    gmm.fit(x)
    buffer = io.BytesIO()
    torch.save(gmm.state_dict(), buffer)
    buffer.seek(0)
    fresh = GaussianMixtureDensity(3, out_keys=["traj_log_prob"])
    fresh.load_state_dict(torch.load(buffer, weights_only=True))
    assert fresh.fitted and fresh.means.shape == (3, 6) and fresh.covariances.shape == (3, 6, 6)
    torch.testing.assert_close(fresh.log_prob(x), gmm.log_prob(x), rtol=0, atol=0)
    td = fresh(TensorDict(achieved_goal=x[:10], batch_size=[10]))
    torch.testing.assert_close(td["traj_log_prob"], gmm.log_prob(x[:10]))
    assert float(fresh.entropy(x)) == pytest.approx(float(-gmm.log_prob(x).mean()))
    # Float32 fits and queries work; a float32 query of a float64 fit returns float32.
    assert gmm.log_prob(x.float()).dtype == torch.float32
    gmm32 = GaussianMixtureDensity(2, generator=torch.Generator().manual_seed(0))
    gmm32.fit(x.float())
    assert gmm32.means.dtype == torch.float32 and torch.isfinite(gmm32.log_prob(x.float())).all()
    with pytest.raises(ValueError, match="at least 3"):
        GaussianMixtureDensity(3).fit(x[:2])
    with pytest.raises(ValueError, match="means_init"):
        GaussianMixtureDensity(3).fit(x, means_init=torch.zeros(2, 6))
    with pytest.raises(ValueError, match="covariance_type"):
        GaussianMixtureDensity(3, covariance_type="tied")


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs CUDA")
def test_cuda_fit_matches_cpu():
    x, _ = _mixture_data(100, 5, seed=10)
    cpu = GaussianMixtureDensity(3, generator=torch.Generator().manual_seed(0))
    cpu.fit(x)
    gpu = GaussianMixtureDensity(3).to("cuda")
    # The same CPU generator draws the same initialisation; the data live on the GPU.
    gpu.fit(x.cuda(), generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(gpu.means.cpu(), cpu.means, rtol=1e-6, atol=1e-6)
    torch.testing.assert_close(gpu.log_prob(x.cuda()).cpu(), cpu.log_prob(x), rtol=1e-6, atol=1e-6)
