"""Random network distillation as a pseudo-density over goals (appendix C, "Density Modeling", RND).

RND (Burda et al., 2019) trains a predictor to match a fixed, randomly initialised target network; the
prediction error is small on familiar inputs and large on novel ones. The paper's variant: target and
predictor are 2-layer MLPs of 256 GELU units, the predictor trained online with SGD (lr 0.1, weight decay
1e-5) on a batch of 256 buffer samples every optimisation step. The reference's code differs: one hidden
layer of 256 ReLU units, 256 outputs, raw (not z-scored) goals, every Linear layer initialised orthogonally
with zero bias (``RNDDensity.reference(dim)``, ``density=rnd_reference``). It is not a density: it only
ranks goals.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.utils import NestedKey
from torch import nn

from torchrl_mega.density.base import OnlineDensityModel

__all__ = ["RNDDensity"]


ACTIVATIONS: dict[str, type[nn.Module]] = {"gelu": nn.GELU, "relu": nn.ReLU}
INITS = ("default", "orthogonal")  # PyTorch's Linear init, or the reference's (orthogonal, zero bias)


def _mlp(
    in_features: int, hidden_features: Sequence[int], out_features: int, activation: type[nn.Module]
) -> nn.Sequential:
    layers: list[nn.Module] = []
    sizes = [in_features, *hidden_features]
    for before, after in zip(sizes[:-1], sizes[1:], strict=True):
        layers += [nn.Linear(before, after), activation()]
    layers.append(nn.Linear(sizes[-1], out_features))
    return nn.Sequential(*layers)


class RNDDensity(OnlineDensityModel):
    """Random network distillation pseudo-density: ``log_prob`` is the NEGATIVE prediction error.

    ``log_prob(x) = -mean_k (predictor(z(x))_k - target(z(x))_k)^2`` with ``z`` the running z-scoring of the
    inputs. It is a pseudo log-density: larger means more familiar (seen more often in training), but it is
    not normalised, so only its ranking is meaningful (MEGA picks the candidate of lowest score; the entropy
    returned by :meth:`entropy` is the mean prediction error, not an entropy).

    :meth:`fit` is one SGD step of the predictor on the mean squared error over the batch; the target network
    is frozen (``requires_grad=False``) but, being random, is part of ``state_dict()``, as are the running
    statistics and the SGD state (``_extra_state``).

    Args:
        dim: goal dimension ``D``.
        hidden_features: hidden sizes of the target and of the predictor (paper: ``(256, 256)``, GELU).
        out_features: size of the embedding to predict. The paper does not give it; 128 by default.
        lr: SGD learning rate (paper: 0.1).
        weight_decay: SGD weight decay (paper: 1e-5).
        activation: ``"gelu"`` (the paper) or ``"relu"`` (the reference's code), or an ``nn.Module`` class.
        normalize: z-score inputs with running statistics (the reference's code: ``False``).
        init: ``"default"`` (PyTorch's Linear init) or ``"orthogonal"`` (the reference's code: orthogonal
            weights, zero biases), for the target and the predictor.
        eps: added to the running standard deviation.
        in_keys: the entry read by :meth:`forward`, default ``["achieved_goal"]``.
        out_keys: the entry written by :meth:`forward`, default ``["log_density"]``.

    Example:
        >>> import torch
        >>> rnd = RNDDensity(2)
        >>> metrics = rnd.fit(torch.randn(256, 2))
        >>> rnd.log_prob(torch.zeros(3, 2)).shape
        torch.Size([3])
        >>> RNDDensity.reference(2).target  # the reference code's variant
        Sequential(
          (0): Linear(in_features=2, out_features=256, bias=True)
          (1): ReLU()
          (2): Linear(in_features=256, out_features=256, bias=True)
        )
    """

    def __init__(
        self,
        dim: int,
        hidden_features: Sequence[int] = (256, 256),
        out_features: int = 128,
        lr: float = 0.1,
        weight_decay: float = 1e-5,
        activation: str | type[nn.Module] = "gelu",
        normalize: bool = True,
        init: str = "default",
        eps: float = 1e-4,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
    ) -> None:
        super().__init__(dim, normalize=normalize, eps=eps, in_keys=in_keys, out_keys=out_keys)
        if isinstance(activation, str):
            if activation not in ACTIVATIONS:
                raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}")
            activation = ACTIVATIONS[activation]
        if init not in INITS:
            raise ValueError(f"init must be one of {list(INITS)}, got {init!r}")
        self.target = _mlp(self.dim, hidden_features, out_features, activation).requires_grad_(False)
        self.predictor = _mlp(self.dim, hidden_features, out_features, activation)
        if init == "orthogonal":
            for layer in (*self.target, *self.predictor):
                if isinstance(layer, nn.Linear):
                    nn.init.orthogonal_(layer.weight)
                    nn.init.zeros_(layer.bias)
        self.optimizer = torch.optim.SGD(self.predictor.parameters(), lr=lr, weight_decay=weight_decay)

    @classmethod
    def reference(cls, dim: int, **kwargs) -> RNDDensity:
        """The reference code's RND: one hidden layer of 256 ReLU units, 256 outputs, raw goals, orthogonal
        weights and zero biases."""
        options = {
            "hidden_features": (256,),
            "out_features": 256,
            "activation": "relu",
            "normalize": False,
            "init": "orthogonal",
        }
        return cls(dim, **{**options, **kwargs})

    def _error(self, z: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            target = self.target(z)
        return (self.predictor(z) - target).square().mean(-1)

    def _loss(self, z: torch.Tensor) -> torch.Tensor:
        return self._error(z).mean()

    def _score(self, z: torch.Tensor) -> torch.Tensor:
        return -self._error(z)

    def log_scale(self) -> float:
        # the score is a negative prediction error, not a log-density: no change of units applies
        return 0.0
