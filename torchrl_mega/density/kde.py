"""Kernel density estimate in torch, numerically equal to scikit-learn's ``KernelDensity``.

MEGA refits this KDE at every optimisation step on 10,000 achieved goals drawn from the buffer, z-scored with
the sample's own mean and standard deviation (+1e-4), with a Gaussian kernel of bandwidth 0.1 (appendix C,
"Density Modeling"). OMEGA fits a second KDE on desired goals normalised with the achieved-goal statistics:
pass ``mean=ag_kde.mean, std=ag_kde.std`` to :meth:`KDEDensity.fit`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict.utils import NestedKey

from torchrl_mega.density.base import DensityModel

__all__ = ["KDEDensity", "kde_log_normalizer"]

_KERNELS = ("gaussian", "exponential")
# Exponents are clamped at (per-query max - _EXP_FLOOR) before exp(). On this CPU torch.exp of float32
# arguments below about -88 (where results become subnormal) is ~60x slower, and float64 below about -708.
# A clamped term contributes at most exp(-80) ~ 1.8e-35 of the largest term, so the sum over N points
# changes by at most N * 1.8e-35 relative (< 1e-30 for N <= 50,000): far below float64 resolution.
_EXP_FLOOR = 80.0


def kde_log_normalizer(kernel: str, bandwidth: float, dim: int) -> float:
    """Log of the kernel's normalisation constant in ``dim`` dimensions, as scikit-learn defines it.

    scikit-learn (``sklearn/neighbors/_binary_tree.pxi.tp``, ``_log_kernel_norm``) uses the unnormalised
    log-kernels ``-r^2 / (2 h^2)`` (Gaussian) and ``-r / h`` (exponential) of the Euclidean distance
    ``r``, and divides by their integrals over R^d:

    - Gaussian: ``(2 pi)^(d/2) h^d``;
    - exponential: ``S_(d-1) Gamma(d) h^d``, with ``S_(d-1) = 2 pi^(d/2) / Gamma(d/2)`` the surface of the
      unit sphere in R^d (for ``d = 1``: ``2 h``).

    Args:
        kernel: ``"gaussian"`` or ``"exponential"``.
        bandwidth: kernel bandwidth ``h > 0``.
        dim: dimension ``d >= 1``.

    Returns:
        ``-log(integral)``, to be added to the log of the kernel sum.

    Example:
        >>> round(kde_log_normalizer("exponential", 1.0, 1), 6) == round(-math.log(2.0), 6)
        True
    """
    if kernel == "gaussian":
        factor = 0.5 * dim * math.log(2.0 * math.pi)
    elif kernel == "exponential":
        # log S_(d-1) = log(2) + (d / 2) log(pi) - lgamma(d / 2), and Gamma(d) = int r^(d-1) e^(-r) dr.
        factor = math.log(2.0) + 0.5 * dim * math.log(math.pi) - math.lgamma(0.5 * dim) + math.lgamma(dim)
    else:
        raise ValueError(f"kernel must be one of {_KERNELS}, got {kernel!r}.")
    return -factor - dim * math.log(bandwidth)


def _floored_logsumexp_(logits: torch.Tensor) -> torch.Tensor:
    """Row-wise logsumexp of a ``[M, N]`` tensor, overwriting it; exponents floored (see ``_EXP_FLOOR``)."""
    row_max = logits.amax(dim=-1, keepdim=True)
    logits.sub_(row_max).clamp_min_(-_EXP_FLOOR).exp_()
    return logits.sum(dim=-1).log_().add_(row_max.squeeze(-1))


class KDEDensity(DensityModel):
    """Kernel density estimate on z-scored goals, equal to scikit-learn's ``KernelDensity`` (atol = rtol = 0).

    :meth:`fit` stores the z-scored fitting sample. :meth:`log_prob` returns the log-density of the KDE in the
    z-scored space, ``log( 1/N sum_j K_h(z(x) - z_j) )`` with the normalised kernel: the quantity
    ``KernelDensity(kernel=kernel, bandwidth=bandwidth).fit(z).score_samples(z(x))`` computes (it is not
    corrected by the Jacobian of the z-scoring; as the correction is a constant per fit, rankings and
    differences of two KDEs sharing the statistics are unaffected). In float64 it equals a brute-force
    evaluation to ~1e-12; scikit-learn's tree traversal agrees to ~1e-10 except on queries of very low
    density (mean kernel value below about ``e^-20`` of its peak), where scikit-learn's own result loses
    precision. In float32 the matrix-product form costs up to about 2e-4 in the log-density in 6-D at
    bandwidth 0.1 (4e-4 at 0.05); use float64 for exact comparisons.

    Computation is dense: squared distances come from one matrix product per chunk of queries (Gaussian),
    or from exact differences (exponential, whose kernel peaks sharply at zero distance where the
    matrix-product form loses precision), followed by a logsumexp whose exponents are floored at 80 below
    each query's largest term (subnormal ``exp`` results are very slow on some CPUs; the floor changes
    results by less than ``N * 1.8e-35`` relative). Queries are processed in chunks of at most
    ``chunk_elements`` query-sample pairs.

    State (the z-scored sample and the statistics) lives in resizable buffers: ``state_dict()`` /
    ``load_state_dict()`` round-trip it, also into a fresh unfitted model, and ``.to(device)`` moves it.
    The buffers take the dtype of the fitting sample; a query is computed in the promoted dtype of the query
    and the sample and returned in the query's dtype.

    Args:
        kernel: ``"gaussian"`` (paper default) or ``"exponential"``.
        bandwidth: kernel bandwidth in the z-scored space (paper: 0.1; note scikit-learn's default is 1.0).
        normalize: z-score goals with the statistics of the fitting sample (or those passed to :meth:`fit`).
            If ``False``, the KDE works on raw goals.
        eps: added to the standard deviation of the fitting sample.
        chunk_elements: largest number of query-sample pairs evaluated at once (bounds memory:
            ``8 * chunk_elements`` bytes in float64). Default: ``2**17`` per torch intra-op thread (1 MiB of
            float64 each, which stays in a core's L2 cache); on a GPU a larger value saves kernel launches.
        in_keys: the entry read by :meth:`forward`, default ``["achieved_goal"]``.
        out_keys: the entry written by :meth:`forward`, default ``["log_density"]``.

    Example:
        >>> import torch
        >>> kde = KDEDensity(kernel="gaussian", bandwidth=0.1)
        >>> metrics = kde.fit(torch.randn(10_000, 3))
        >>> kde.log_prob(torch.zeros(5, 3)).shape
        torch.Size([5])
        >>> desired = KDEDensity()  # OMEGA: desired goals in the achieved-goal normalisation
        >>> _ = desired.fit(torch.randn(1_000, 3) + 1.0, mean=kde.mean, std=kde.std)
    """

    _resizable_buffers = ("samples", "mean", "std")

    def __init__(
        self,
        kernel: str = "gaussian",
        bandwidth: float = 0.1,
        normalize: bool = True,
        eps: float = 1e-4,
        chunk_elements: int | None = None,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
    ) -> None:
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        if kernel not in _KERNELS:
            raise ValueError(f"kernel must be one of {_KERNELS}, got {kernel!r}.")
        if not bandwidth > 0:
            raise ValueError(f"bandwidth must be positive, got {bandwidth}.")
        if chunk_elements is not None and chunk_elements < 1:
            raise ValueError(f"chunk_elements must be positive, got {chunk_elements}.")
        self.kernel = kernel
        self.bandwidth = float(bandwidth)
        self.normalize = bool(normalize)
        self.eps = float(eps)
        self.chunk_elements = None if chunk_elements is None else int(chunk_elements)
        self.register_buffer("samples", torch.empty(0, 0))
        self.register_buffer("mean", torch.empty(0))
        self.register_buffer("std", torch.empty(0))

    @property
    def fitted(self) -> bool:
        return self.samples.shape[0] > 0

    @property
    def event_dim(self) -> int | None:
        return self.samples.shape[1] if self.fitted else None

    @torch.no_grad()
    def fit(
        self,
        samples: torch.Tensor,
        mean: torch.Tensor | None = None,
        std: torch.Tensor | None = None,
    ) -> dict[str, float]:
        """Replaces the KDE's sample by ``samples`` (shape ``[N, D]``), z-scored.

        Args:
            samples: the fitting sample, e.g. 10,000 achieved goals drawn with replacement from the buffer.
            mean: optional external mean ``[D]`` for the z-scoring (OMEGA's desired-goal KDE uses the
                achieved-goal KDE's ``mean``).
            std: optional external standard deviation ``[D]``, used as given (no ``eps`` added: pass another
                KDE's ``std``, which already includes it). ``mean`` and ``std`` go together.

        Returns:
            ``{"n_samples": N}``.
        """
        x = self._check_samples(samples)
        if (mean is None) != (std is None):
            raise ValueError("Pass both mean and std, or neither.")
        if mean is not None:
            if not self.normalize:
                raise ValueError("mean/std were passed to a KDEDensity built with normalize=False.")
            mean = torch.as_tensor(mean).to(device=x.device, dtype=x.dtype).expand(x.shape[1]).clone()
            std = torch.as_tensor(std).to(device=x.device, dtype=x.dtype).expand(x.shape[1]).clone()
            if not bool((std > 0).all()):
                raise ValueError("std must be positive.")
        elif self.normalize:
            mean = x.mean(0)
            std = x.std(0, correction=0) + self.eps  # population std, as NumPy's default
        else:
            mean = torch.zeros(x.shape[1], dtype=x.dtype, device=x.device)
            std = torch.ones(x.shape[1], dtype=x.dtype, device=x.device)
        self.samples = (x - mean) / std
        self.mean = mean
        self.std = std
        return {"n_samples": float(x.shape[0])}

    def normalize_goals(self, x: torch.Tensor) -> torch.Tensor:
        """Maps raw goals ``[..., D]`` into the KDE's z-scored space."""
        if not self.fitted:
            raise RuntimeError("KDEDensity.normalize_goals was called before fit().")
        return (x - self.mean.to(x.dtype)) / self.std.to(x.dtype)

    @torch.no_grad()
    def _log_prob(self, x: torch.Tensor) -> torch.Tensor:
        dtype = torch.promote_types(x.dtype, self.samples.dtype)
        samples = self.samples.to(dtype)
        z = (x.to(dtype) - self.mean.to(dtype)) / self.std.to(dtype)
        n, dim = samples.shape
        h = self.bandwidth
        offset = kde_log_normalizer(self.kernel, h, dim) - math.log(n)
        out = torch.empty(z.shape[0], dtype=dtype, device=z.device)
        chunk = self.chunk_elements
        if chunk is None:
            # About 1 MiB of float64 per intra-op thread: each thread's share stays in its L2 cache, and more
            # threads get proportionally fewer (costly to synchronise) parallel regions.
            chunk = 2**17 * torch.get_num_threads()
        rows = max(1, min(z.shape[0], chunk // n))
        if self.kernel == "gaussian":
            # -|z - s|^2 / (2 h^2) = z.s / h^2 - |s|^2 / (2 h^2) - |z|^2 / (2 h^2): the last term is constant
            # per query, so it is added after the logsumexp and each chunk is a single addmm.
            inv_h2 = 1.0 / (h * h)
            weights = samples.t() * inv_h2
            bias = samples.square().sum(1) * (-0.5 * inv_h2)
            # One [rows, N] workspace for all chunks, every step in place: small chunks stay in cache and no
            # large tensor is allocated (fresh pages) per chunk.
            work = torch.empty(rows, n, dtype=dtype, device=z.device)
            for start in range(0, z.shape[0], rows):
                zq = z[start : start + rows]
                logits = torch.addmm(bias, zq, weights, out=work[: zq.shape[0]])
                lse = _floored_logsumexp_(logits)
                out[start : start + rows] = lse - zq.square().sum(1) * (0.5 * inv_h2) + offset
        else:
            for start in range(0, z.shape[0], rows):
                zq = z[start : start + rows]
                # Exact differences (not the matrix-product form): the kernel peaks at zero distance, where
                # sqrt of a cancelled squared distance would be far off in float32.
                dist = torch.cdist(zq, samples, compute_mode="donot_use_mm_for_euclid_dist")
                out[start : start + rows] = _floored_logsumexp_(dist.mul_(-1.0 / h)) + offset
        return out

    def log_scale(self) -> float:
        return float(self.std.double().log().sum()) if self.fitted and self.normalize else 0.0

    @torch.no_grad()
    def sample(self, num: int, generator: torch.Generator | None = None) -> torch.Tensor:
        """``num`` raw goals drawn from the KDE itself: a random fitted point plus kernel noise ``[num, D]``.

        The noise is drawn in the z-scored space (bandwidth ``h``): Gaussian ``h * N(0, I)``; exponential
        (density proportional to ``exp(-|u| / h)``), a uniform direction times a radius ``~ Gamma(D, h)``.
        """
        if not self.fitted:
            raise RuntimeError("KDEDensity.sample was called before fit().")
        n, dim = self.samples.shape
        device, dtype = self.samples.device, self.samples.dtype
        index = torch.randint(n, (num,), device=device, generator=generator)
        noise = torch.randn(num, dim, device=device, dtype=dtype, generator=generator)
        if self.kernel == "exponential":
            # radial density r^(D-1) exp(-r / h): Gamma(D, scale h), as a sum of D exponentials
            radius = -torch.rand(num, dim, device=device, dtype=dtype, generator=generator).log().sum(1)
            noise = noise / noise.norm(dim=1, keepdim=True) * radius[:, None]
        z = self.samples[index] + self.bandwidth * noise
        return z * self.std + self.mean

    def entropy(
        self,
        samples: torch.Tensor | None = None,
        num_samples: int = 500,
        generator: torch.Generator | None = None,
    ) -> torch.Tensor:
        """Entropy of the goals in goal units, ``-mean(log_prob(x)) + sum(log std)``.

        Without ``samples``, ``x`` are ``num_samples`` draws from the KDE itself (:meth:`sample`), as the
        reference estimates the achieved-goal entropy it logs (500 every 250 fits).

        Example:
            >>> import math, torch
            >>> kde = KDEDensity(bandwidth=0.1)
            >>> _ = kde.fit(torch.rand(5000, 2) * 10)  # uniform on [0, 10]^2: entropy log(100) = 4.6
            >>> abs(float(kde.entropy(num_samples=2000)) - math.log(100)) < 0.3
            True
        """
        if samples is None:
            samples = self.sample(num_samples, generator=generator)
        return super().entropy(samples)

    def extra_repr(self) -> str:
        return (
            f"kernel={self.kernel!r}, bandwidth={self.bandwidth}, normalize={self.normalize}, "
            f"eps={self.eps}, n_samples={self.samples.shape[0]}"
        )
