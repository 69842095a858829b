"""The interface shared by every density model: a TensorDictModule that maps goals to log-densities.

A density model is fitted (or updated online) from batches of replay-buffer samples with :meth:`fit`, and
then scores goals with :meth:`log_prob`. As a TensorDict module it reads one entry (``in_keys``, default
``"achieved_goal"``) and writes one entry (``out_keys``, default ``"log_density"``).

All state (fitted samples, normalisation statistics, network weights, optimiser state) lives in the module's
``state_dict``, so a checkpoint of the model restores it exactly, including into a fresh, never-fitted
instance.
"""

from __future__ import annotations

import copy
from collections.abc import Callable, Sequence
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from tensordict.utils import NestedKey

from torchrl_mega.stats import RunningMeanStd

__all__ = ["DensityModel", "OnlineDensityModel", "RunningMeanStd"]


def _key_list(keys: NestedKey | Sequence[NestedKey]) -> list[NestedKey]:
    # A bare string or a tuple of strings is one (nested) key, as elsewhere in tensordict.
    if isinstance(keys, str) or (isinstance(keys, tuple) and all(isinstance(k, str) for k in keys)):
        return [keys]
    return list(keys)


class DensityModel(TensorDictModuleBase):
    """Base class of the density models (KDE, RealNVP flow, RND, Gaussian mixture).

    Subclasses implement :meth:`fit`, :meth:`_log_prob` and :attr:`fitted`. :meth:`log_prob` checks that the
    model was fitted and that the last dimension of the query matches, then calls :meth:`_log_prob`, which
    receives a query already moved to the model's device and returns one value per query row.

    Buffers whose shape is only known after the first fit (for example a KDE's stored sample) are listed in
    ``_resizable_buffers``: loading a state dict first resizes them to the stored shapes, so a checkpoint
    loads into a fresh, unfitted model.

    Args:
        in_keys: the single entry read by :meth:`forward` (goals of shape ``[..., D]``), as a one-key list or
            a bare (nested) key. Defaults to ``["achieved_goal"]``.
        out_keys: the single entry written by :meth:`forward` (log-densities of shape ``[...]``).
            Defaults to ``["log_density"]``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl_mega.density import KDEDensity
        >>> kde = KDEDensity()
        >>> _ = kde.fit(torch.randn(500, 2))
        >>> td = kde(TensorDict(achieved_goal=torch.randn(8, 2), batch_size=[8]))
        >>> td["log_density"].shape
        torch.Size([8])
    """

    _resizable_buffers: tuple[str, ...] = ()

    def __init__(
        self,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
    ) -> None:
        super().__init__()
        in_keys = ["achieved_goal"] if in_keys is None else _key_list(in_keys)
        out_keys = ["log_density"] if out_keys is None else _key_list(out_keys)
        if len(in_keys) != 1 or len(out_keys) != 1:
            raise ValueError(
                f"{type(self).__name__} reads one entry and writes one entry, got in_keys={in_keys} and "
                f"out_keys={out_keys}."
            )
        self.in_keys = in_keys
        self.out_keys = out_keys

    # ----------------------------------------------------------------------------------------------------
    # Interface
    @property
    def fitted(self) -> bool:
        """Whether :meth:`fit` has been called at least once (or a fitted state was loaded)."""
        raise NotImplementedError

    @property
    def event_dim(self) -> int | None:
        """The goal dimension ``D`` the model expects, or ``None`` while it is not known yet."""
        raise NotImplementedError

    def fit(self, samples: torch.Tensor) -> dict[str, float]:
        """Refits the model (KDE, GMM) or takes one online update (flow, RND) on ``samples`` ``[N, D]``.

        Returns a dict of scalar metrics (e.g. ``{"loss": ...}``).
        """
        raise NotImplementedError

    def _log_prob(self, x: torch.Tensor) -> torch.Tensor:
        """Log-density of ``x`` (shape ``[M, D]``, on the model's device) as a tensor of shape ``[M]``."""
        raise NotImplementedError

    def _device(self) -> torch.device:
        """The device of the model's state (the first buffer or parameter)."""
        for t in self.buffers():
            return t.device
        for t in self.parameters():
            return t.device
        return torch.device("cpu")

    # ----------------------------------------------------------------------------------------------------
    # Shared machinery
    def log_prob(self, x: torch.Tensor) -> torch.Tensor:
        """(Pseudo) log-density of goals ``x`` of shape ``[..., D]``; returns shape ``[...]``.

        The result has the dtype and device of ``x``. Any number of leading batch dimensions is accepted.

        Raises:
            RuntimeError: if the model was never fitted.
            ValueError: if the last dimension of ``x`` is not the model's goal dimension.
        """
        if not self.fitted:
            raise RuntimeError(
                f"{type(self).__name__}.log_prob was called before the model was fitted: call fit(samples) "
                "first (or load a fitted state_dict)."
            )
        if not torch.is_floating_point(x):
            raise TypeError(f"{type(self).__name__}.log_prob expects a floating point tensor, got {x.dtype}.")
        dim = self.event_dim
        if x.ndim == 0 or x.shape[-1] != dim:
            raise ValueError(
                f"{type(self).__name__} models {dim}-dimensional points, got a query of shape "
                f"{tuple(x.shape)}."
            )
        batch_shape = x.shape[:-1]
        flat = x.reshape(-1, dim).to(self._device())
        out = self._log_prob(flat)
        return out.reshape(batch_shape).to(device=x.device, dtype=x.dtype)

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        """Writes ``log_prob(tensordict[in_key])`` into ``tensordict[out_key]`` and returns the tensordict."""
        tensordict.set(self.out_keys[0], self.log_prob(tensordict.get(self.in_keys[0])))
        return tensordict

    def log_scale(self) -> float:
        """``sum(log std)`` of the z-scoring the model's log-density lives in (0 when it models raw goals):
        what turns an entropy of z-scored goals into one of the goals themselves."""
        return 0.0

    def entropy(self, samples: torch.Tensor) -> torch.Tensor:
        """Monte Carlo entropy in goal units: ``-mean(log_prob(samples)) + log_scale()``.

        Without the ``log_scale`` term a model on z-scored goals gives the same value however far the goals
        spread (uniform goals on ``[0, 1]^2`` and on ``[0, 10]^2`` alike); with it, the values of runs and
        selectors can be compared (appendix Figure 11, middle).

        Args:
            samples: points of shape ``[..., D]``, ideally fresh samples of the modelled distribution.

        Returns:
            A 0-dim tensor.
        """
        return -self.log_prob(samples).mean() + self.log_scale()

    def _check_samples(
        self, samples: torch.Tensor, dim: int | None = None, min_rows: int = 1
    ) -> torch.Tensor:
        """Validates a ``[N, D]`` fitting batch and moves it to the model's device."""
        if not torch.is_floating_point(samples):
            raise TypeError(
                f"{type(self).__name__}.fit expects a floating point tensor, got {samples.dtype}."
            )
        if samples.ndim != 2:
            raise ValueError(
                f"{type(self).__name__}.fit expects samples of shape [N, D], got {tuple(samples.shape)}."
            )
        if samples.shape[0] < min_rows:
            raise ValueError(
                f"{type(self).__name__}.fit needs at least {min_rows} samples, got {samples.shape[0]}."
            )
        if dim is not None and samples.shape[1] != dim:
            raise ValueError(
                f"{type(self).__name__} models {dim}-dimensional points, got samples of shape "
                f"{tuple(samples.shape)}."
            )
        return samples.to(self._device())

    def _load_from_state_dict(
        self, state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys, error_msgs
    ):
        # Buffers such as a KDE's sample change size with every fit: give the local buffer the stored
        # shape and dtype (on the local device) so that the default loader can copy into it.
        for name in self._resizable_buffers:
            key = prefix + name
            if key in state_dict and isinstance(state_dict[key], torch.Tensor):
                stored = state_dict[key]
                self._buffers[name] = torch.empty(stored.shape, dtype=stored.dtype, device=self._device())
        super()._load_from_state_dict(
            state_dict, prefix, local_metadata, strict, missing_keys, unexpected_keys, error_msgs
        )


class OnlineDensityModel(DensityModel):
    """Base of the neural density models trained online (flow, RND): one optimiser step per :meth:`fit`.

    :meth:`fit` first merges the batch into the running input statistics (:class:`RunningMeanStd`, exact
    count-weighted mean and variance of every sample passed to ``fit`` so far), then takes one optimiser step
    on the loss of the batch z-scored with the updated statistics. :meth:`log_prob` z-scores queries with the
    same statistics and never builds a graph (training goes only through ``fit``).

    The optimiser's state is part of the module's state: ``state_dict()`` carries it under the module's
    ``_extra_state`` entry (``{"optimizer": optimizer.state_dict()}``), ``load_state_dict()`` restores it,
    and ``.to(device)`` / ``.double()`` also convert the optimiser's state tensors.

    Subclasses build their networks, set ``self.optimizer`` and implement :meth:`_loss` (a scalar from a
    z-scored batch ``[N, D]``) and :meth:`_score` (a ``[M]`` score from z-scored queries ``[M, D]``).

    Args:
        dim: goal dimension ``D``.
        normalize: z-score inputs with the running statistics.
        eps: added to the running standard deviation.
        in_keys: the entry read by :meth:`forward`, default ``["achieved_goal"]``.
        out_keys: the entry written by :meth:`forward`, default ``["log_density"]``.

    Example:
        >>> from torchrl_mega.density import FlowDensity
        >>> flow = FlowDensity(2, hidden_features=(32, 32))
        >>> isinstance(flow, OnlineDensityModel)
        True
    """

    optimizer: torch.optim.Optimizer

    def __init__(
        self,
        dim: int,
        normalize: bool = True,
        eps: float = 1e-4,
        in_keys: Sequence[NestedKey] | None = None,
        out_keys: Sequence[NestedKey] | None = None,
    ) -> None:
        super().__init__(in_keys=in_keys, out_keys=out_keys)
        if dim < 1:
            raise ValueError(f"dim must be positive, got {dim}.")
        self.dim = int(dim)
        self.normalize = bool(normalize)
        self.input_stats = RunningMeanStd(self.dim, eps=eps)
        self.register_buffer("num_updates", torch.zeros((), dtype=torch.int64))

    @property
    def fitted(self) -> bool:
        return int(self.num_updates) > 0

    @property
    def event_dim(self) -> int:
        return self.dim

    def _dtype(self) -> torch.dtype:
        return next(self.parameters()).dtype

    def _loss(self, z: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def _score(self, z: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def _normalize(self, x: torch.Tensor) -> torch.Tensor:
        return self.input_stats.normalize(x) if self.normalize else x

    def fit(self, samples: torch.Tensor) -> dict[str, float]:
        """One optimiser step on the batch ``samples`` (shape ``[N, D]``); returns ``{"loss": ...}``.

        The batch first updates the running input statistics, then is z-scored with them.
        """
        x = self._check_samples(samples, dim=self.dim).to(self._dtype())
        if self.normalize:
            self.input_stats.update(x)
        loss = self._loss(self._normalize(x))
        self.optimizer.zero_grad(set_to_none=True)
        loss.backward()
        self.optimizer.step()
        self.num_updates.add_(1)
        return {"loss": float(loss.detach())}

    @torch.no_grad()
    def _log_prob(self, x: torch.Tensor) -> torch.Tensor:
        return self._score(self._normalize(x.to(self._dtype())))

    def log_scale(self) -> float:
        return float(self.input_stats.std.log().sum()) if self.normalize else 0.0

    def get_extra_state(self) -> dict[str, Any]:
        return {"optimizer": self.optimizer.state_dict()}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        # Optimizer.load_state_dict keeps tensors that already have the right device and dtype, and the
        # optimiser updates them in place: copy, so that two models loaded from one state never share them.
        # It casts the moments to each parameter's device and dtype.
        self.optimizer.load_state_dict(copy.deepcopy(state["optimizer"]))

    def _apply(self, fn: Callable[[torch.Tensor], torch.Tensor], recurse: bool = True):
        # Parameters keep their identity through .to()/.double(), so the optimiser still holds them, but
        # its state tensors (e.g. Adam's moments) would stay behind: convert them too. "step" counters stay
        # on the CPU in float32, where non-capturable optimisers expect them.
        out = super()._apply(fn, recurse=recurse)
        optimizer = self.__dict__.get("optimizer")
        if optimizer is not None:
            for state in optimizer.state.values():
                for key, value in state.items():
                    if key != "step" and isinstance(value, torch.Tensor):
                        state[key] = fn(value)
        return out
