"""Gaussian mixture fitted by EM in torch, for the MEP baseline (appendix C, Eqs. 30-32).

MEP (Zhao et al., 2019) models each trajectory by the concatenation of its achieved goals,
``tau = [g'_0; ...; g'_T]`` (so ``D`` can be ~150), with a 3-component full-covariance Gaussian mixture, and
prioritises replay by the rank of the trajectories' negative log-likelihood.

The EM iterations follow scikit-learn's ``GaussianMixture`` (same M-step, the same regularisation of the
covariance diagonal, the same Cholesky-of-precision parameterisation and the same stopping rule), so given the
same initial parameters both reach the same fit.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict.utils import NestedKey

from torchrl_mega.density.base import DensityModel

__all__ = ["GaussianMixtureDensity"]

_COVARIANCE_TYPES = ("full", "diag")
_INITS = ("kmeans", "k-means++", "random")


class GaussianMixtureDensity(DensityModel):
    """Gaussian mixture density refitted by EM on each call to :meth:`fit`; ``log_prob`` is its log-density.

    Each :meth:`fit` initialises the parameters, then alternates E- and M-steps until the mean log-likelihood
    (computed in the E-step, as scikit-learn's ``lower_bound_``) changes by less than ``tol`` or ``max_iter``
    iterations ran. Initialisation (``init_params``):

    - ``"kmeans"`` (default, as scikit-learn): k-means++ seeding then Lloyd iterations until the assignment
      is stable (at most ``kmeans_iter``), hard responsibilities from the final assignment;
    - ``"k-means++"``: k-means++ seeding, hard responsibilities from the nearest seed (scikit-learn instead
      gives responsibility only to the seed points themselves);
    - ``"random"``: uniform random responsibilities, normalised per sample (as scikit-learn's, this starts
      every component near the global mean, where EM can stop at once on well-separated data).

    Randomness comes from ``generator`` (a ``torch.Generator``; the global RNG when ``None``). Explicit
    ``weights_init`` / ``means_init`` / ``precisions_init`` passed to :meth:`fit` override the corresponding
    initial parameters, as in scikit-learn.

    The data are not normalised: the density is over the raw inputs. Parameters live in resizable buffers
    (``weights [K]``, ``means [K, D]``, ``covariances`` and ``precisions_cholesky`` ``[K, D, D]`` for
    ``"full"``, ``[K, D]`` for ``"diag"``), which take the dtype of the fitting data and round-trip through
    ``state_dict()``. For ``D`` in the hundreds, fit in float64: float32 Cholesky factorisations of nearly
    singular covariances can fail.

    Args:
        n_components: number of components ``K`` (MEP: 3).
        covariance_type: ``"full"`` or ``"diag"``.
        reg_covar: added to the diagonal of every covariance.
        max_iter: largest number of EM iterations per fit.
        tol: convergence threshold on the change of the mean log-likelihood.
        init_params: ``"kmeans"``, ``"k-means++"`` or ``"random"`` (see above).
        kmeans_iter: largest number of Lloyd iterations of the ``"kmeans"`` initialisation.
        generator: default random generator of the initialisation.
        in_keys: the entry read by :meth:`forward`, default ``["achieved_goal"]``.
        out_keys: the entry written by :meth:`forward`, default ``["log_density"]``.

    Example:
        >>> import torch
        >>> gmm = GaussianMixtureDensity(n_components=2, generator=torch.Generator().manual_seed(0))
        >>> x = torch.cat([torch.randn(200, 2) - 5, torch.randn(200, 2) + 5]).double()
        >>> metrics = gmm.fit(x)
        >>> bool(metrics["converged"])
        True
        >>> sorted(gmm.means[:, 0].round().tolist())
        [-5.0, 5.0]
    """

    _resizable_buffers = ("weights", "means", "covariances", "precisions_cholesky")

    def __init__(
        self,
        n_components: int = 3,
        covariance_type: str = "full",
        reg_covar: float = 1e-6,
        max_iter: int = 100,
        tol: float = 1e-3,
        init_params: str = "kmeans",
        kmeans_iter: int = 100,
        generator: torch.Generator | None = None,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
    ) -> None:
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        if n_components < 1:
            raise ValueError(f"n_components must be positive, got {n_components}.")
        if covariance_type not in _COVARIANCE_TYPES:
            raise ValueError(f"covariance_type must be one of {_COVARIANCE_TYPES}, got {covariance_type!r}.")
        if init_params not in _INITS:
            raise ValueError(f"init_params must be one of {_INITS}, got {init_params!r}.")
        if max_iter < 1:
            raise ValueError(f"max_iter must be at least 1, got {max_iter}.")
        if reg_covar < 0:
            raise ValueError(f"reg_covar must be non-negative, got {reg_covar}.")
        self.n_components = int(n_components)
        self.covariance_type = covariance_type
        self.reg_covar = float(reg_covar)
        self.max_iter = int(max_iter)
        self.tol = float(tol)
        self.init_params = init_params
        self.kmeans_iter = int(kmeans_iter)
        self.generator = generator
        self.register_buffer("weights", torch.empty(0))
        self.register_buffer("means", torch.empty(0, 0))
        self.register_buffer("covariances", torch.empty(0))
        self.register_buffer("precisions_cholesky", torch.empty(0))

    @property
    def fitted(self) -> bool:
        return self.means.shape[0] > 0

    @property
    def event_dim(self) -> int | None:
        return self.means.shape[1] if self.fitted else None

    # ----------------------------------------------------------------------------------------------------
    # Initialisation
    @staticmethod
    def _draw(generator: torch.Generator | None, probs: torch.Tensor) -> int:
        """One index drawn with probabilities proportional to ``probs``, on the generator's device."""
        device = probs.device if generator is None else generator.device
        return int(torch.multinomial(probs.to(device), 1, generator=generator))

    def _kmeans_pp(self, x: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        """k-means++ seeding: each new centre is drawn with probability proportional to D(x)^2."""
        n = x.shape[0]
        first = self._draw(generator, torch.ones(n, dtype=x.dtype, device=x.device))
        centers = [x[first]]
        closest = (x - x[first]).square().sum(1)
        for _ in range(1, self.n_components):
            # All remaining points coincide with centres: any point will do.
            probs = closest if bool(closest.sum() > 0) else torch.ones_like(closest)
            idx = self._draw(generator, probs)
            centers.append(x[idx])
            closest = torch.minimum(closest, (x - x[idx]).square().sum(1))
        return torch.stack(centers)

    def _initial_resp(self, x: torch.Tensor, generator: torch.Generator | None) -> torch.Tensor:
        n, k = x.shape[0], self.n_components
        if self.init_params == "random":
            device = x.device if generator is None else generator.device
            resp = torch.rand(n, k, generator=generator, device=device, dtype=x.dtype).to(x.device)
            return resp / resp.sum(1, keepdim=True)
        centers = self._kmeans_pp(x, generator)
        labels = torch.cdist(x, centers).argmin(1)
        if self.init_params == "kmeans":
            for _ in range(self.kmeans_iter):
                onehot = torch.nn.functional.one_hot(labels, k).to(x.dtype)
                counts = onehot.sum(0)
                # An empty cluster keeps its previous centre.
                sums = onehot.t() @ x
                centers = torch.where(counts[:, None] > 0, sums / counts.clamp_min(1)[:, None], centers)
                new_labels = torch.cdist(x, centers).argmin(1)
                if bool((new_labels == labels).all()):
                    break
                labels = new_labels
        return torch.nn.functional.one_hot(labels, k).to(x.dtype)

    # ----------------------------------------------------------------------------------------------------
    # EM
    def _estimate_parameters(
        self, x: torch.Tensor, resp: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """M-step: component masses, means and (regularised) covariances from responsibilities ``[N, K]``."""
        nk = resp.sum(0) + 10 * torch.finfo(resp.dtype).eps
        means = (resp.t() @ x) / nk[:, None]
        if self.covariance_type == "full":
            diff = x[None, :, :] - means[:, None, :]  # [K, N, D]
            cov = (resp.t()[:, :, None] * diff).transpose(1, 2) @ diff / nk[:, None, None]
            cov.diagonal(dim1=-2, dim2=-1).add_(self.reg_covar)
        else:
            cov = (resp.t() @ (x * x)) / nk[:, None] - means.square() + self.reg_covar
        return nk, means, cov

    def _precision_cholesky(self, cov: torch.Tensor) -> torch.Tensor:
        """Upper-triangular ``P`` with ``P P^T`` the precision (``L^-T`` for ``cov = L L^T``), as sklearn."""
        message = (
            "Fitting the mixture model failed because some components have ill-defined empirical covariance "
            "(for instance caused by singleton or collapsed samples). Try to decrease the number of "
            "components, increase reg_covar, or fit float64 data."
        )
        if self.covariance_type == "full":
            chol, info = torch.linalg.cholesky_ex(cov)
            if bool((info != 0).any()):
                raise ValueError(message)
            eye = torch.eye(cov.shape[-1], dtype=cov.dtype, device=cov.device).expand_as(cov)
            return torch.linalg.solve_triangular(chol, eye, upper=False).transpose(-2, -1)
        if bool((cov <= 0).any()):
            raise ValueError(message)
        return cov.rsqrt()

    def _precision_cholesky_from_precisions(self, precisions: torch.Tensor) -> torch.Tensor:
        if self.covariance_type == "full":
            # Upper factor U with U U^T = precision: flip, lower Cholesky, flip back.
            flipped = precisions.flip(-2, -1)
            chol, info = torch.linalg.cholesky_ex(flipped)
            if bool((info != 0).any()):
                raise ValueError("precisions_init must be symmetric positive definite.")
            return chol.flip(-2, -1)
        return precisions.sqrt()

    def _weighted_log_prob(
        self,
        x: torch.Tensor,
        weights: torch.Tensor,
        means: torch.Tensor,
        prec_chol: torch.Tensor,
    ) -> torch.Tensor:
        """``log w_k + log N(x | mu_k, Sigma_k)`` of shape ``[N, K]``."""
        dim = x.shape[1]
        if self.covariance_type == "full":
            log_det = prec_chol.diagonal(dim1=-2, dim2=-1).log().sum(-1)  # [K]
            y = x[None, :, :] @ prec_chol - (means[:, None, :] @ prec_chol)  # [K, N, D]
            maha = y.square().sum(-1).t()  # [N, K]
        else:
            log_det = prec_chol.log().sum(-1)
            precisions = prec_chol.square()
            maha = (
                (means.square() * precisions).sum(1)
                - 2.0 * (x @ (means * precisions).t())
                + (x * x) @ precisions.t()
            )
        return -0.5 * (dim * math.log(2.0 * math.pi) + maha) + log_det + weights.log()

    @torch.no_grad()
    def fit(
        self,
        samples: torch.Tensor,
        weights_init: torch.Tensor | None = None,
        means_init: torch.Tensor | None = None,
        precisions_init: torch.Tensor | None = None,
        generator: torch.Generator | None = None,
    ) -> dict[str, float]:
        """Fits the mixture to ``samples`` of shape ``[N, D]`` by EM (a fresh fit each call).

        Args:
            samples: the data, e.g. MEP's concatenated achieved-goal trajectories ``[N, (T + 1) * G]``.
            weights_init: optional initial mixing weights ``[K]``.
            means_init: optional initial means ``[K, D]``.
            precisions_init: optional initial precision matrices (``[K, D, D]`` full, ``[K, D]`` diag).
            generator: random generator of this fit's initialisation (defaults to the constructor's).

        Returns:
            ``{"lower_bound": mean log-likelihood at the last E-step, "n_iter": EM iterations,
            "converged": 1.0 or 0.0}``.
        """
        x = self._check_samples(samples, min_rows=max(2, self.n_components))
        n, dim = x.shape
        k = self.n_components
        generator = self.generator if generator is None else generator

        def _as(t: torch.Tensor | None, shape: tuple[int, ...], name: str) -> torch.Tensor | None:
            if t is None:
                return None
            t = torch.as_tensor(t).to(device=x.device, dtype=x.dtype)
            if tuple(t.shape) != shape:
                raise ValueError(f"{name} must have shape {shape}, got {tuple(t.shape)}.")
            return t

        weights_init = _as(weights_init, (k,), "weights_init")
        means_init = _as(means_init, (k, dim), "means_init")
        prec_shape = (k, dim, dim) if self.covariance_type == "full" else (k, dim)
        precisions_init = _as(precisions_init, prec_shape, "precisions_init")

        if weights_init is not None and means_init is not None and precisions_init is not None:
            weights, means = weights_init, means_init
        else:
            nk, means, cov = self._estimate_parameters(x, self._initial_resp(x, generator))
            weights = nk / n if weights_init is None else weights_init
            means = means if means_init is None else means_init
        # (The covariances themselves are first needed after the first M-step, which recomputes them.)
        if precisions_init is not None:
            prec_chol = self._precision_cholesky_from_precisions(precisions_init)
        else:
            prec_chol = self._precision_cholesky(cov)

        lower_bound = -math.inf
        converged = False
        n_iter = 0
        for n_iter in range(1, self.max_iter + 1):  # noqa: B007  (n_iter is reported after the loop)
            previous = lower_bound
            weighted = self._weighted_log_prob(x, weights, means, prec_chol)
            log_norm = torch.logsumexp(weighted, dim=1)
            resp = (weighted - log_norm[:, None]).exp()
            nk, means, cov = self._estimate_parameters(x, resp)
            weights = nk / nk.sum()
            prec_chol = self._precision_cholesky(cov)
            lower_bound = float(log_norm.mean())
            if abs(lower_bound - previous) < self.tol:
                converged = True
                break

        self.weights = weights
        self.means = means
        self.covariances = cov
        self.precisions_cholesky = prec_chol
        return {"lower_bound": lower_bound, "n_iter": float(n_iter), "converged": float(converged)}

    @torch.no_grad()
    def _log_prob(self, x: torch.Tensor) -> torch.Tensor:
        dtype = torch.promote_types(x.dtype, self.means.dtype)
        weighted = self._weighted_log_prob(
            x.to(dtype), self.weights.to(dtype), self.means.to(dtype), self.precisions_cholesky.to(dtype)
        )
        return torch.logsumexp(weighted, dim=1)

    def extra_repr(self) -> str:
        return (
            f"n_components={self.n_components}, covariance_type={self.covariance_type!r}, "
            f"reg_covar={self.reg_covar}, max_iter={self.max_iter}, tol={self.tol}, "
            f"init_params={self.init_params!r}"
        )
