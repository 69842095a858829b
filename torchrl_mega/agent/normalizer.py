"""Observation / goal normalisation as in Plappert et al. (2018), used by the paper (appendix C)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import torch
from tensordict import NestedKey, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.envs.utils import ExplorationType, exploration_type

from torchrl_mega.stats import RunningMeanStd


class ObsGoalNormalizer(nn.Module):
    """Clip raw inputs, z-score them with running statistics, clip again.

    ``y = clip((clip(x, +-clip_raw) - mean) / max(sqrt(var + eps), std_min), +-clip_norm)``, per feature of
    the concatenated (observation, goal) vector. Statistics change only through :meth:`update`, called on
    states collected while acting (:class:`NormalizerUpdate` in the exploration policy), never on replayed
    or relabeled batches. With ``prior_count`` the statistics start from a prior of mean 0 and variance 1
    weighing that many samples, as the reference's running statistics do (count 1e-4): a feature the env
    never varies then keeps a variance of about ``prior_count * (1 + mean^2) / n`` instead of 0.

    The statistics (``count``, ``mean``, ``m2``: a float64 :class:`~torchrl_mega.stats.RunningMeanStd`, exact
    over every update) are deliberately *not* parameters or buffers of this module: TorchRL loss modules copy
    the parameters and buffers of their networks into functional (and target) copies, and the target networks
    must read the same, live statistics as the online ones. They are saved through ``get_extra_state`` (so
    they are in the owning network's ``state_dict``) and follow ``.to(device)``.

    Args:
        size: number of features.
        clip_raw: clip applied to raw inputs. Defaults to 200.
        clip_norm: clip applied after z-scoring. Defaults to 5.
        eps: added to the variance. Defaults to 1e-8 (the paper's reference code).
        std_min: a floor on the standard deviation. Defaults to 0 (none, as the paper's reference code).
            Why one may be wanted: a goal coordinate the env never varies (FetchPush's and FetchStack2's goal
            heights) has variance 0, so with ``eps`` alone the std is 1e-4 and an achieved goal 0.2 mm off
            that height (a resting or nudged block) is z-scored to -2: every relabeled goal is then told
            apart from every real one by that input alone, and HER stops generalising. Plappert et al.'s
            normaliser floors the std at 0.01 (``agent.norm_std_min=0.01``).
        prior_count: weight of the (mean 0, variance 1) prior the statistics start from. Defaults to 0
            (exact statistics of the inputs); the reference uses 1e-4 (``agent.norm_prior_count``).

    Example:
        >>> norm = ObsGoalNormalizer(3)
        >>> norm.update(torch.randn(1000, 3) * 10 + 4)
        >>> y = norm(torch.randn(5, 3) * 10 + 4)
        >>> bool(y.abs().max() <= 5)
        True
    """

    def __init__(
        self,
        size: int,
        clip_raw: float = 200.0,
        clip_norm: float = 5.0,
        eps: float = 1e-8,
        std_min: float = 0.0,
        prior_count: float = 0.0,
    ) -> None:
        super().__init__()
        self.size = size
        self.clip_raw = clip_raw
        self.clip_norm = clip_norm
        self.eps = eps
        self.std_min = std_min
        self.prior_count = float(prior_count)
        # Held outside the module tree (object.__setattr__ skips nn.Module's registration), so that its
        # buffers are neither this module's buffers nor in its state_dict: see the class docstring. Only its
        # count, mean and m2 are used; the std is this class's own (eps on the variance, std_min).
        object.__setattr__(self, "_stats", RunningMeanStd(size, dtype=torch.float64))
        self._refresh()

    @property
    def count(self) -> torch.Tensor:
        """Number of inputs seen (int64 scalar)."""
        return self._stats.count

    @property
    def mean(self) -> torch.Tensor:
        """Running mean of the clipped inputs (float64)."""
        return self._stats.mean

    @property
    def m2(self) -> torch.Tensor:
        """Running sum of squared deviations of the clipped inputs (float64)."""
        return self._stats.m2

    def _refresh(self) -> None:
        # float32 copies for forward; before any update the variance is taken as 1. torch.where rather
        # than a Python test of the count, so that an update on CUDA does not synchronise.
        stats = self._stats
        if self.prior_count > 0:  # the data merged with a prior of mean 0, variance 1, weight prior_count
            n, c = stats.count.to(stats.m2.dtype), self.prior_count
            mean = stats.mean * (n / (n + c))
            var = (stats.m2 + c + stats.mean.square() * (c * n / (n + c))) / (n + c)
        else:
            mean = stats.mean
            var = torch.where(stats.count > 0, stats.var, torch.ones_like(stats.m2))
        self._mean32 = mean.float()
        std = (var + self.eps).sqrt().clamp_min(self.std_min)
        self._inv_std32 = std.reciprocal().float()

    @torch.no_grad()
    def update(self, x: torch.Tensor) -> None:
        """Adds a batch ``[..., size]`` of raw inputs, clipped, to the running statistics."""
        x = x.to(self.mean.device, torch.float64).clamp(-self.clip_raw, self.clip_raw)
        self._stats.update(x)
        self._refresh()

    @property
    def std(self) -> torch.Tensor:
        """The float32 standard deviation :meth:`forward` divides by."""
        return self._inv_std32.reciprocal()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = x.clamp(-self.clip_raw, self.clip_raw)
        return ((x - self._mean32.to(x.dtype)) * self._inv_std32.to(x.dtype)).clamp(
            -self.clip_norm, self.clip_norm
        )

    def _apply(self, fn, recurse: bool = True):
        # Move the statistics with the module; keep them float64 whatever dtype is asked for.
        self._stats._apply(lambda t: fn(t).to(torch.float64) if t.is_floating_point() else fn(t))
        self._refresh()
        return super()._apply(fn, recurse)

    def get_extra_state(self) -> dict[str, Any]:
        # The payload of the first versions, count as a float64 scalar: either version reads the other's.
        return {"count": self.count.to(torch.float64), "mean": self.mean.clone(), "m2": self.m2.clone()}

    def set_extra_state(self, state: dict[str, Any]) -> None:
        count = state["count"]
        self.count.copy_(count.round() if count.is_floating_point() else count)
        self.mean.copy_(state["mean"])
        self.m2.copy_(state["m2"])
        self._refresh()

    def extra_repr(self) -> str:
        return (
            f"size={self.size}, clip_raw={self.clip_raw}, clip_norm={self.clip_norm}, "
            f"std_min={self.std_min}, prior_count={self.prior_count}, count={int(self.count)}"
        )


class NormalizerUpdate(TensorDictModuleBase):
    """Feeds the states a policy acts on to an :class:`ObsGoalNormalizer`, before the actor reads them.

    The first module of the exploration policy (:meth:`~torchrl_mega.agent.GoalConditionedAgent.
    exploration_policy`): as the reference, the statistics are updated with each state collected while
    acting in training, and that state is then normalised with statistics that include it. It updates only
    under ``ExplorationType.RANDOM``, the mode TorchRL's collectors act in (not, say, when a collector calls
    the policy once at construction to learn its outputs), and writes nothing; greedy evaluation and the
    selectors' Q-values use the actor alone and never update.

    Args:
        normalizer: the normaliser shared by the actor and the critic.
        in_keys: the entries concatenated in the normaliser's order, e.g. ``["observation",
            "desired_goal"]`` (the actor's ``in_keys``).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> norm = ObsGoalNormalizer(3)
        >>> from torchrl.envs.utils import ExplorationType, set_exploration_type
        >>> update = NormalizerUpdate(norm, ["observation", "desired_goal"])
        >>> with set_exploration_type(ExplorationType.RANDOM):
        ...     td = TensorDict({"observation": torch.ones(4, 2), "desired_goal": torch.zeros(4, 1)}, [4])
        ...     td = update(td)
        >>> int(norm.count), norm.mean.tolist()
        (4, [1.0, 1.0, 0.0])
    """

    def __init__(self, normalizer: ObsGoalNormalizer, in_keys: Sequence[NestedKey]) -> None:
        super().__init__()
        self.__dict__["normalizer"] = normalizer  # referenced, not owned: it is saved with the networks
        self.in_keys = list(in_keys)
        self.out_keys: list[NestedKey] = []

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        if exploration_type() is ExplorationType.RANDOM:
            self.__dict__["normalizer"].update(torch.cat([tensordict.get(k) for k in self.in_keys], -1))
        return tensordict
