"""Benchmark: torch ``KDEDensity`` refit + scoring against scikit-learn ``KernelDensity`` (fit + score).

MEGA refits its KDE at every optimisation step on 10,000 buffer goals and scores candidate goals (100 per
env). This script times one refit + one scoring call for both implementations on the same data (10,000
samples of a clustered goal distribution, queries drawn from the same distribution, as candidates are),
for goal dimensions 2, 3 and 6 and 100 and 1,000 queries, and reports the median over repeats.

Both sides include the z-scoring: ours inside ``fit``/``log_prob``, scikit-learn's as NumPy code before
``fit``/``score_samples``. scikit-learn's tree-based KDE is single-threaded; torch runs with the thread
counts given by ``--threads`` (each row says which). ``max |diff|`` compares our log-densities (in the
row's dtype) with scikit-learn's float64 ``score_samples``; ``vs exact`` with a brute-force float64
reference (exact differences, unfloored logsumexp), and ``sk vs exact`` is scikit-learn's own error: its
tree traversal subtracts bounds in log space and loses precision on queries of very low density
(log-density below about -20 in 6-D at bandwidth 0.1), so there ``max |diff|`` measures scikit-learn.

Usage::

    python benchmarks/kde_vs_sklearn.py                       # 1 and 2 threads, float32 and float64
    python benchmarks/kde_vs_sklearn.py --threads 1 --repeats 11 --kernels gaussian,exponential
"""

from __future__ import annotations

import argparse
import math
import statistics
import time

import numpy as np
import torch
from sklearn.neighbors import KernelDensity

from torchrl_mega.density import KDEDensity, kde_log_normalizer


def goal_like_data(n: int, dim: int, generator: torch.Generator) -> torch.Tensor:
    """Clustered, anisotropic goals: a mixture of 8 Gaussians of different widths in a box, float64."""
    centers = torch.rand(8, dim, generator=generator, dtype=torch.float64) * 10.0 - 5.0
    widths = torch.rand(8, 1, generator=generator, dtype=torch.float64) * 0.9 + 0.1
    comp = torch.randint(0, 8, (n,), generator=generator)
    noise = torch.randn(n, dim, generator=generator, dtype=torch.float64)
    return centers[comp] + widths[comp] * noise


def median_ms(fn, repeats: int) -> float:
    fn()  # warm-up (allocations, lazy initialisation)
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return 1e3 * statistics.median(times)


def sklearn_fit_score(x: np.ndarray, q: np.ndarray, kernel: str, bandwidth: float, eps: float) -> np.ndarray:
    mean = x.mean(0)
    std = x.std(0) + eps
    kde = KernelDensity(kernel=kernel, bandwidth=bandwidth).fit((x - mean) / std)
    return kde.score_samples((q - mean) / std)


def exact_log_density(
    x: torch.Tensor, q: torch.Tensor, kernel: str, bandwidth: float, eps: float
) -> np.ndarray:
    """Brute-force float64 reference: exact pairwise differences and an unfloored logsumexp."""
    mean, std = x.mean(0), x.std(0, correction=0) + eps
    z, zq = (x - mean) / std, (q - mean) / std
    dist = torch.cdist(zq, z, compute_mode="donot_use_mm_for_euclid_dist")
    log_kernel = -0.5 * (dist / bandwidth) ** 2 if kernel == "gaussian" else -dist / bandwidth
    log_norm = kde_log_normalizer(kernel, bandwidth, x.shape[1]) - math.log(x.shape[0])
    return (torch.logsumexp(log_kernel, dim=1) + log_norm).numpy()


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--threads", default="1,2", help="comma-separated torch thread counts")
    parser.add_argument("--dims", default="2,3,6")
    parser.add_argument("--queries", default="100,1000")
    parser.add_argument("--kernels", default="gaussian")
    parser.add_argument("--dtypes", default="float32,float64")
    parser.add_argument("--n-samples", type=int, default=10_000)
    parser.add_argument("--bandwidth", type=float, default=0.1)
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()

    threads = [int(t) for t in args.threads.split(",")]
    dims = [int(d) for d in args.dims.split(",")]
    n_queries = [int(q) for q in args.queries.split(",")]
    kernels = args.kernels.split(",")
    dtypes = [getattr(torch, name) for name in args.dtypes.split(",")]
    eps = 1e-4

    print(
        f"KDE refit + scoring, {args.n_samples} samples, bandwidth {args.bandwidth}, "
        f"median of {args.repeats} (torch {torch.__version__}; scikit-learn KernelDensity is single-threaded)"
    )
    header = (
        f"{'threads':>7} {'kernel':>11} {'dtype':>7} {'dim':>3} {'queries':>7} {'ours ms':>9} "
        f"{'sklearn ms':>10} {'speed-up':>8} {'max |diff|':>10} {'vs exact':>9} {'sk vs exact':>11}"
    )
    for n_threads in threads:
        torch.set_num_threads(n_threads)
        print(f"\n# torch.set_num_threads({n_threads}); torch.get_num_threads() = {torch.get_num_threads()}")
        print(header)
        for kernel in kernels:
            for dim in dims:
                # One draw, split: queries are fresh points of the sample's distribution.
                data = goal_like_data(
                    args.n_samples + max(n_queries), dim, torch.Generator().manual_seed(args.seed + dim)
                )
                x64 = data[: args.n_samples]
                for m in n_queries:
                    q64 = data[args.n_samples : args.n_samples + m]
                    x_np, q_np = x64.numpy(), q64.numpy()
                    reference = sklearn_fit_score(x_np, q_np, kernel, args.bandwidth, eps)
                    exact = exact_log_density(x64, q64, kernel, args.bandwidth, eps)
                    sk_err = float(np.abs(reference - exact).max())
                    sk_ms = median_ms(
                        lambda x_np=x_np, q_np=q_np, kernel=kernel: sklearn_fit_score(
                            x_np, q_np, kernel, args.bandwidth, eps
                        ),
                        args.repeats,
                    )
                    for dtype in dtypes:
                        x, q = x64.to(dtype), q64.to(dtype)
                        kde = KDEDensity(kernel=kernel, bandwidth=args.bandwidth, eps=eps)

                        def ours(kde=kde, x=x, q=q):
                            kde.fit(x)
                            return kde.log_prob(q)

                        result = ours().double().numpy()
                        diff = float(np.abs(result - reference).max())
                        err = float(np.abs(result - exact).max())
                        ours_ms = median_ms(ours, args.repeats)
                        print(
                            f"{n_threads:>7} {kernel:>11} {str(dtype).split('.')[-1]:>7} {dim:>3} {m:>7} "
                            f"{ours_ms:>9.2f} {sk_ms:>10.2f} {sk_ms / ours_ms:>7.1f}x {diff:>10.2e} "
                            f"{err:>9.1e} {sk_err:>11.1e}"
                        )


if __name__ == "__main__":
    main()
