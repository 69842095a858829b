"""RealNVP normalising flow over goals, trained online (appendix C, "Density Modeling", Flow).

The paper's flow: 3 pairs of alternating affine coupling layers, each coupling's shift and log-scale given by
a 2-layer MLP of 256 leaky-ReLU units, trained with Adam (lr 1e-3) on a mini-batch of 1,000 buffer samples
every 2 optimisation steps. :meth:`FlowDensity.fit` is one such update; the caller decides how often.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import zuko
from tensordict.utils import NestedKey

from torchrl_mega.density.base import OnlineDensityModel

__all__ = ["FlowDensity"]


class FlowDensity(OnlineDensityModel):
    """RealNVP density (zuko) on goals z-scored with running statistics.

    The flow is ``zuko.flows.RealNVP(dim, transforms=num_transforms, hidden_features=hidden_features,
    activation=torch.nn.LeakyReLU)``: affine couplings whose masks alternate (zuko's checkered mask
    ``arange(dim) % 2 == i % 2`` for coupling ``i``), so 6 transforms are 3 alternating pairs, on a standard
    normal base.

    :meth:`fit` is one Adam step on the mean negative log-likelihood of the batch (z-scored after merging the
    batch into the running statistics, see :class:`~torchrl_mega.density.base.OnlineDensityModel`).
    :meth:`log_prob` is the flow's log-density of the z-scored query (no Jacobian correction for the
    z-scoring, as for :class:`~torchrl_mega.density.KDEDensity`).

    ``state_dict()`` holds the flow's weights, the running statistics, the update count and, under
    ``_extra_state``, the Adam state, so a checkpoint resumes training exactly.

    Args:
        dim: goal dimension ``D``.
        num_transforms: number of coupling transforms (paper: 6, i.e. 3 pairs).
        hidden_features: hidden sizes of each coupling's MLP (paper: ``(256, 256)``).
        lr: Adam learning rate (paper: 1e-3).
        normalize: z-score inputs with running statistics.
        eps: added to the running standard deviation.
        in_keys: the entry read by :meth:`forward`, default ``["achieved_goal"]``.
        out_keys: the entry written by :meth:`forward`, default ``["log_density"]``.

    Example:
        >>> import torch
        >>> flow = FlowDensity(2, hidden_features=(64, 64))
        >>> for _ in range(3):
        ...     metrics = flow.fit(torch.randn(1000, 2))
        >>> flow.log_prob(torch.zeros(4, 2)).shape
        torch.Size([4])
    """

    def __init__(
        self,
        dim: int,
        num_transforms: int = 6,
        hidden_features: Sequence[int] = (256, 256),
        lr: float = 1e-3,
        normalize: bool = True,
        eps: float = 1e-4,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
    ) -> None:
        super().__init__(dim, normalize=normalize, eps=eps, in_keys=in_keys, out_keys=out_keys)
        self.flow = zuko.flows.RealNVP(
            self.dim,
            transforms=int(num_transforms),
            hidden_features=list(hidden_features),
            activation=torch.nn.LeakyReLU,
        )
        self.optimizer = torch.optim.Adam(self.flow.parameters(), lr=lr)

    def _loss(self, z: torch.Tensor) -> torch.Tensor:
        return -self.flow().log_prob(z).mean()

    def _score(self, z: torch.Tensor) -> torch.Tensor:
        return self.flow().log_prob(z)
