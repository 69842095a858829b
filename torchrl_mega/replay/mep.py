"""The MEP baseline's trajectory-prioritised replay, as the authors' reference implementation, on TorchRL's
``PrioritizedSampler``.

MEP (Zhao et al., 2019; appendix C, "MEP", Eqs. 30-32) fits a Gaussian mixture to trajectories of achieved
goals and replays the less likely trajectories more often. The reference, which this module follows:

- each trajectory is the concatenation of the achieved goals of its ``T`` next states, ``T x G`` features
  (the start state's achieved goal is not part of it);
- the mixture is scikit-learn's ``BayesianGaussianMixture`` with 3 components and a finite Dirichlet
  weight prior (``"dirichlet_distribution"``), refitted on the stored trajectories once per 5,000
  environment steps;
- with ``nll`` the mixture's negative log-likelihood and ``c = min nll`` at the last fit, a trajectory's
  surprise is ``q = max(nll - c, 0) / sum(nll - c)`` (Eq. 31; trajectories stored after the fit are scored
  with that fit's ``c`` and sum);
- trajectory ``i`` is replayed with probability proportional to ``(rank(q_i) - 1) ** (1 / 1.01)`` (dense
  ranks among the stored trajectories), then one of its steps uniformly: each of its ``L`` stored
  transitions has the priority ``p / L`` in a ``PrioritizedSampler`` with ``alpha=1``. Eq. 32 of the appendix,
  ``rank / sum(rank)``, is not what the reference computes: there the least surprising trajectory is never
  replayed and the ranks are sharpened by the exponent.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from sklearn.exceptions import ConvergenceWarning
from sklearn.mixture import BayesianGaussianMixture
from tensordict import NestedKey
from tensordict.utils import unravel_key
from torchrl.data.replay_buffers.samplers import PrioritizedSampler
from torchrl.data.replay_buffers.storages import Storage, TensorStorage

from torchrl_mega.keys import GoalKeys, resolve
from torchrl_mega.replay.writer import EPISODE_KEY, STEP_KEY, STEPS_LEFT_KEY

__all__ = ["MEPSampler", "mep_priorities", "rank"]

RANK_METHODS = ("dense", "average", "ordinal", "min")
Relabel = Callable[[Storage, torch.Tensor], dict[str, Any]]
MEP_FILE = "mep_sampler.pt"


def rank(x: torch.Tensor, method: str = "dense") -> torch.Tensor:
    """1-based ranks of a 1-D tensor, ties handled like ``scipy.stats.rankdata(x, method)``.

    Args:
        x: the values ``[M]``.
        method: ``"dense"``, ``"average"``, ``"ordinal"`` or ``"min"``.

    Example:
        >>> import torch
        >>> x = torch.tensor([3.0, 1.0, 3.0, 2.0])
        >>> rank(x, "dense").tolist(), rank(x, "average").tolist(), rank(x, "min").tolist()
        ([3.0, 1.0, 3.0, 2.0], [3.5, 1.0, 3.5, 2.0], [3.0, 1.0, 3.0, 2.0])
    """
    if method not in RANK_METHODS:
        raise ValueError(f"rank method must be one of {RANK_METHODS}, got {method!r}")
    if method == "ordinal":
        out = torch.empty(x.shape[0], dtype=torch.float64, device=x.device)
        out[torch.argsort(x, stable=True)] = torch.arange(
            1, x.shape[0] + 1, dtype=torch.float64, device=x.device
        )
        return out
    _, inverse, counts = torch.unique(x, sorted=True, return_inverse=True, return_counts=True)
    if method == "dense":
        return (inverse + 1).to(torch.float64)
    first = (torch.cumsum(counts, 0) - counts + 1).to(torch.float64)
    if method == "min":
        return first[inverse]
    return (first + (counts - 1).to(torch.float64) / 2)[inverse]


def mep_priorities(q: torch.Tensor, method: str = "dense", temperature: float = 1.0) -> torch.Tensor | None:
    """The reference's trajectory probabilities ``(rank(q) - 1) ** (1 / (temperature + 0.01))``, normalised.

    Args:
        q: the trajectories' surprises ``[M]`` (any increasing function of their negative log-likelihood).
        method: how ties are ranked (see :func:`rank`); the reference: ``"dense"``.
        temperature: the reference's 1.0 gives the exponent ``1 / 1.01``.

    Returns:
        ``[M]`` probabilities, or ``None`` when every weight is 0 (all surprises equal).

    Example:
        >>> import torch
        >>> p = mep_priorities(torch.tensor([0.3, 0.0, 0.6, 0.1]))
        >>> [round(v, 4) for v in p.tolist()]
        [0.3336, 0.0, 0.4984, 0.168]
    """
    weights = (rank(q, method) - 1).pow(1.0 / (temperature + 0.01))
    total = weights.sum()
    return weights / total if bool(total > 0) else None


class MEPSampler(PrioritizedSampler):
    """TorchRL's ``PrioritizedSampler`` fed MEP's trajectory priorities: trajectories by the rank of their
    surprise, then a step uniformly.

    Every stored transition of trajectory ``i`` (length ``L_i``, probability ``p_i``) gets the priority
    ``p_i / L_i`` (``alpha=1``), so a draw picks trajectory ``i`` with probability ``p_i`` and then each of
    its steps alike, as the reference samples. No importance weights by default (``beta=0``, as the
    reference): the batch then has no ``"priority_weight"``.

    Needs the episode bookkeeping of :class:`~torchrl_mega.replay.RFAABWriter` (``"episode"``,
    ``"episode_step"``, ``"episode_steps_left"``): a stored trajectory is a run of slots from a step-0 slot to
    its last step, all of one episode (the surviving tail of an episode partly overwritten by a wrapped writer
    has no step-0 slot and is not replayed). Its features are the achieved goals of its next states,
    ``("next", achieved_goal)`` at steps ``0 .. T - 1``, concatenated; a shorter (terminated) episode is
    padded by repeating its final one.

    Environment steps are counted from the transitions the buffer hands to :meth:`extend` (each collector
    batch, finished episodes or not). At the first :meth:`sample` after every ``fit_every`` (5,000) of them,
    a ``BayesianGaussianMixture`` is refitted on the stored trajectories (all of them, as the reference, or
    ``fit_trajectories`` drawn at random) and every stored trajectory is rescored; trajectories stored between
    fits are scored with the current mixture at the first :meth:`sample` after their write, and every stored
    transition's priority is rewritten then (ranks are among all stored trajectories). Until the first fit
    (or when every trajectory is equally surprising) transitions are drawn uniformly. A fit that raises keeps
    the previous mixture. The mixture's random state is drawn from torch's generator, so
    ``torch.manual_seed`` makes fits repeatable; the draws are the ``PrioritizedSampler``'s (NumPy's global
    generator unless the buffer has one).

    TD-error priorities combine with MEP's by product: ``rb.update_priority(index, p)`` or TorchRL's
    ``rb.update_tensordict_priority(batch)`` (any float dtype) sets a factor ``w`` on the slots ``index``, and
    slot ``j`` of trajectory ``i`` is drawn with probability proportional to ``(p_i / L_i) * w_j`` (no
    exponent is applied to ``w``: pass ``td_error ** alpha`` for a PER-style ``alpha``). Factors are 1
    until set; a newly written slot gets the largest factor set so far (as a ``PrioritizedSampler`` gives new
    data its largest priority). They survive MEP's refits and rescoring.

    Relabeling composes on top: ``RFAABSampler(ratios, reward_fn, sampler=MEPSampler(T))``. The state
    (:meth:`state_dict`, :meth:`dumps`) is MEP's and the TD-error factors, not the priority trees, which the
    next :meth:`sample` rebuilds from it.

    Args:
        episode_length: ``T``, the length of full episodes (``T x G`` features). ``None``: the longest stored
            episode at the first fit.

    Keyword Args:
        max_capacity: the priority trees' size. ``None`` (default): the storage's ``max_size``, taken when
            the buffer first writes or samples.
        keys: the goal-env key layout; ``achieved_goal_key``, where given, wins over it.
        achieved_goal_key: features: ``("next", achieved_goal_key)``. Defaults to the layout's
            ``achieved_goal``.
        n_components: mixture components. Defaults to 3.
        weight_concentration_prior_type: the mixture's weight prior. Defaults to
            ``"dirichlet_distribution"`` (a finite Dirichlet prior on the weights, as the reference);
            ``"dirichlet_process"`` is scikit-learn's default.
        fit_every: environment steps between refits. Defaults to 5,000.
        fit_trajectories: trajectories per fit (``None``: all stored, as the reference). Defaults to ``None``.
        min_trajectories: stored trajectories needed for a fit (at least ``n_components``). Defaults to 3.
        rank_method: ties in the ranking, as ``scipy.stats.rankdata``: ``"dense"`` (the reference),
            ``"average"``, ``"min"``, ``"ordinal"``.
        temperature: the priority exponent is ``1 / (temperature + 0.01)``. Defaults to 1.0.
        mixture_kwargs: further ``BayesianGaussianMixture`` arguments (scikit-learn's defaults otherwise, as
            the reference: full covariances, ``max_iter=100``, ``tol=1e-3``, ``reg_covar=1e-6``).
        beta: the ``PrioritizedSampler``'s importance-sampling exponent. Defaults to 0 (none).
        eps: added to every priority, so the never-replayed trajectories keep a positive (negligible)
            one, as the ``PrioritizedSampler`` needs. Priorities average 1. Defaults to ``1e-12``.
        device: the priority trees' device (see ``PrioritizedSampler``).
        relabel: deprecated: ``(storage, index) -> info`` applied to the sampled indices; use
            ``RFAABSampler(..., sampler=MEPSampler(...))`` instead.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl_mega.replay import RFAABSampler, RFAABWriter
        >>> reward_fn = lambda ag, g: -((ag - g).norm(dim=-1) > 0.1).float()
        >>> mep = MEPSampler(5, fit_every=100)
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1000), writer=RFAABWriter(),
        ...     sampler=RFAABSampler("future_4", reward_fn, sampler=mep), batch_size=32)
        >>> for _ in range(20):
        ...     ag = torch.randn(6, 2).cumsum(0)
        ...     done = torch.zeros(5, 1, dtype=torch.bool); done[-1] = True
        ...     _ = rb.extend(TensorDict({"achieved_goal": ag[:-1], "desired_goal": torch.zeros(5, 2),
        ...         ("next", "achieved_goal"): ag[1:], ("next", "done"): done}, [5]))
        >>> rb.sample()["desired_goal"].shape
        torch.Size([32, 2])
        >>> mep.fits, mep.priorities()[1].shape
        (1, torch.Size([20]))
    """

    def __init__(
        self,
        episode_length: int | None = None,
        *,
        max_capacity: int | None = None,
        keys: GoalKeys | None = None,
        achieved_goal_key: NestedKey | None = None,
        n_components: int = 3,
        weight_concentration_prior_type: str = "dirichlet_distribution",
        fit_every: int = 5_000,
        fit_trajectories: int | None = None,
        min_trajectories: int = 3,
        rank_method: str = "dense",
        temperature: float = 1.0,
        mixture_kwargs: Mapping[str, Any] | None = None,
        beta: float = 0.0,
        eps: float = 1e-12,
        device: torch.device | str | None = None,
        relabel: Relabel | None = None,
    ) -> None:
        if fit_every < 1:
            raise ValueError(f"fit_every must be positive, got {fit_every}")
        if rank_method not in RANK_METHODS:
            raise ValueError(f"rank_method must be one of {RANK_METHODS}, got {rank_method!r}")
        # alpha 1: the tree holds the probabilities themselves; float64: sums over a million slots stay exact.
        super().__init__(max_capacity, alpha=1.0, beta=beta, eps=eps, dtype=torch.float64, device=device)
        if relabel is not None:
            warnings.warn(
                "MEPSampler(relabel=...) is deprecated: use RFAABSampler(..., sampler=MEPSampler(...))",
                DeprecationWarning,
                stacklevel=2,
            )
        self.episode_length = None if episode_length is None else int(episode_length)
        self.next_achieved_key = unravel_key(("next", resolve(keys, "achieved_goal", achieved_goal_key)))
        self.n_components = int(n_components)
        self.weight_concentration_prior_type = weight_concentration_prior_type
        self.fit_every = int(fit_every)
        self.fit_trajectories = None if fit_trajectories is None else int(fit_trajectories)
        self.min_trajectories = max(int(min_trajectories), self.n_components)
        self.rank_method = rank_method
        self.temperature = float(temperature)
        self.mixture_kwargs = dict(mixture_kwargs or {})
        self.relabel = relabel
        self.model: BayesianGaussianMixture | None = None
        self.env_steps = 0
        self.calls = 0
        self.fits = 0
        self.failed_fits = 0
        self._fit_period = 0  # env_steps // fit_every at the last fit attempt
        # Eq. 31's shift and scale from the last fit: later trajectories are scored against them.
        self._offset = 0.0
        self._scale = 1.0
        # Surprises of the trajectories seen so far, by episode id (sorted), from the current mixture.
        self._scored_episode = torch.zeros(0, dtype=torch.long)
        self._scored_q = torch.zeros(0, dtype=torch.float64)
        # The table of the last refresh: trajectory start slots, lengths, episode ids and probabilities.
        self._start = torch.zeros(0, dtype=torch.long)
        self._length = torch.zeros(0, dtype=torch.long)
        self._episode = torch.zeros(0, dtype=torch.long)
        self._priority: torch.Tensor | None = None
        self._q: torch.Tensor | None = None
        # Per slot: MEP's priority at the last refresh, and the TD-error factor (None until one is set).
        self._slot_priority: torch.Tensor | None = None
        self._td_factor: torch.Tensor | None = None
        self._td_max = 1.0
        # The trees lag the storage after a write or a load; a due fit waits for more trajectories.
        self._stale = True
        self._too_few_to_fit = False

    @property
    def fitted(self) -> bool:
        return self.model is not None

    # -- the priority trees: sized by the storage when not given -----------------------------------------
    def _init(self) -> None:
        if self._max_capacity is None:
            self._sum_tree = self._min_tree = None
            self._max_priority = None
            return
        super()._init()

    def _maybe_init_from_storage(self, storage: Storage | None) -> None:
        if self._max_capacity is None:
            if storage is None:
                raise RuntimeError("MEPSampler(max_capacity=None) takes its size from the buffer's storage")
            self._max_capacity = int(storage.max_size)
            super()._init()
        super()._maybe_init_from_storage(storage)

    # -- env steps and writes ------------------------------------------------------------------------------
    def extend(self, index: torch.Tensor) -> None:
        # The writer returns one index per incoming transition (-1 while its episode is unfinished).
        super().extend(index)
        self.env_steps += int(torch.as_tensor(index).numel())

    def add(self, index: int | torch.Tensor) -> None:
        super().add(index)
        self.env_steps += int(torch.as_tensor(index).numel())

    def mark_update(self, index: int | torch.Tensor, *, storage: Storage | None = None) -> None:
        # Written slots get their priority at the next sample, with every other slot's (the ranks move).
        self._stale = True
        if self._td_factor is not None:
            index = torch.as_tensor(index, dtype=torch.long).reshape(-1)
            self._td_factor[index[index >= 0].to(self._td_factor.device)] = self._td_max

    def update_priority(
        self,
        index: int | torch.Tensor,
        priority: float | torch.Tensor,
        *,
        storage: Storage | None = None,
    ) -> None:
        """Sets the TD-error factor of the slots ``index`` (``-1`` entries are skipped); the sampling
        probability of a slot is MEP's priority times its factor (see the class notes)."""
        self._maybe_init_from_storage(storage)
        index = torch.as_tensor(index, dtype=torch.long).reshape(-1)
        priority = torch.as_tensor(priority).detach().to(device=index.device, dtype=torch.float64)
        priority = priority.expand(index.shape) if priority.numel() == 1 else priority.reshape(index.shape)
        valid = index >= 0
        index, priority = index[valid], priority[valid]
        if index.numel() == 0:
            return
        if not bool((torch.isfinite(priority) & (priority >= 0)).all()):
            raise ValueError("MEPSampler.update_priority: priorities must be finite and non-negative")
        if self._td_factor is None:
            self._td_factor = torch.ones(self._max_capacity, dtype=torch.float64)
        self._td_factor[index.cpu()] = priority.cpu()
        self._td_max = max(self._td_max, float(priority.max()))
        slot = self._slot_priority
        if not self._stale and slot is not None and int(index.max()) < slot.shape[0]:
            on = index.to(slot.device)
            combined = slot[on] * self._td_factor[on.cpu()].to(slot.device)
            super().update_priority(on, combined, storage=storage)

    # -- trajectories ----------------------------------------------------------------------------------
    def trajectories(self, storage: TensorStorage) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """``(start slot, length, episode id)`` of every complete stored trajectory."""
        n = len(storage)
        data = storage._storage
        step = data.get(STEP_KEY)[:n].reshape(n)
        episode = data.get(EPISODE_KEY)[:n].reshape(n)
        left = data.get(STEPS_LEFT_KEY)[:n].reshape(n)
        start = (step == 0).nonzero().squeeze(-1)
        end = start + left[start]
        inside = end < n
        start, end = start[inside], end[inside]
        intact = episode[end] == episode[start]
        start, end = start[intact], end[intact]
        return start, end - start + 1, episode[start]

    def features(self, storage: TensorStorage, start: torch.Tensor, length: torch.Tensor) -> torch.Tensor:
        """``[M, T * G]`` float64 concatenated next achieved goals of the given trajectories."""
        horizon = self.episode_length if self.episode_length is not None else int(length.max())
        pos = torch.arange(horizon, device=start.device)
        # Past its end a shorter episode repeats its final next achieved goal.
        slot = torch.minimum(start[:, None] + pos[None], (start + length - 1)[:, None])
        goals = storage._storage.get(self.next_achieved_key)[slot].to(torch.float64)  # [M, T, G]
        return goals.reshape(goals.shape[0], -1)

    def _nll(self, storage: TensorStorage, start: torch.Tensor, length: torch.Tensor) -> torch.Tensor:
        """The mixture's negative log-likelihood of the given trajectories, ``[M]`` float64."""
        assert self.model is not None
        out = torch.empty(start.shape[0], dtype=torch.float64)
        chunk = 4096
        for i in range(0, start.shape[0], chunk):
            x = self.features(storage, start[i : i + chunk], length[i : i + chunk]).cpu().numpy()
            out[i : i + chunk] = torch.from_numpy(-self.model.score_samples(x))
        return out.to(start.device)

    def _surprise(self, nll: torch.Tensor) -> torch.Tensor:
        return (nll - self._offset).clamp_min(0.0) / self._scale

    def _fit(self, storage: TensorStorage, start: torch.Tensor, length: torch.Tensor) -> torch.Tensor | None:
        """Refits the mixture; returns the surprises of the given trajectories (``None``: the fit failed)."""
        if self.episode_length is None:
            self.episode_length = int(length.max())
        pick = torch.arange(start.shape[0], device=start.device)
        if self.fit_trajectories is not None and self.fit_trajectories < start.shape[0]:
            pick = torch.randperm(start.shape[0], device=start.device)[: self.fit_trajectories]
        model = BayesianGaussianMixture(
            n_components=self.n_components,
            weight_concentration_prior_type=self.weight_concentration_prior_type,
            random_state=int(torch.randint(2**31 - 1, ())),
            **self.mixture_kwargs,
        )
        try:
            with warnings.catch_warnings():
                # Not converging within max_iter is routine here (the reference ignores it): see converged_.
                warnings.simplefilter("ignore", ConvergenceWarning)
                model.fit(self.features(storage, start[pick], length[pick]).cpu().numpy())
        except (ValueError, np.linalg.LinAlgError):
            self.failed_fits += 1
            return None
        self.model = model
        self.fits += 1
        nll = self._nll(storage, start, length)
        self._offset = float(nll.min())
        total = float((nll - self._offset).sum())
        self._scale = total if total > 0 else 1.0
        return self._surprise(nll)

    def _lookup(
        self, storage: TensorStorage, start: torch.Tensor, length: torch.Tensor, episode: torch.Tensor
    ) -> torch.Tensor:
        """Cached surprises by episode id; trajectories not seen yet are scored now."""
        q = torch.empty(start.shape[0], dtype=torch.float64, device=start.device)
        known = self._scored_episode.to(episode.device)
        if known.numel():
            pos = torch.searchsorted(known, episode).clamp_max(known.numel() - 1)
            hit = known[pos] == episode
            q[hit] = self._scored_q.to(episode.device)[pos[hit]]
        else:
            hit = torch.zeros_like(episode, dtype=torch.bool)
        new = (~hit).nonzero().squeeze(-1)
        if new.numel():
            q[new] = self._surprise(self._nll(storage, start[new], length[new]))
        return q

    def _fit_due(self) -> bool:
        return self.env_steps // self.fit_every > self._fit_period and not self._too_few_to_fit

    def _refresh(self, storage: TensorStorage) -> None:
        """Refits if due, rescores, and rewrites the priority of every stored slot."""
        start, length, episode = self.trajectories(storage)
        self._start, self._length, self._episode = start, length, episode
        self._priority = self._q = None
        period = self.env_steps // self.fit_every
        q = None
        self._too_few_to_fit = False
        if period > self._fit_period:
            if start.shape[0] >= self.min_trajectories:
                self._fit_period = period  # one attempt per period, failed or not
                q = self._fit(storage, start, length)
            else:
                self._too_few_to_fit = True  # until the next write
        if q is None and self.fitted:
            q = self._lookup(storage, start, length, episode)
        if q is not None:
            order = torch.argsort(episode)
            self._scored_episode, self._scored_q = episode[order], q[order]
            self._q, self._priority = q, mep_priorities(q, self.rank_method, self.temperature)
        n = len(storage)
        if self._priority is None:  # uniform over every stored slot
            slot_priority = torch.ones(n, dtype=torch.float64, device=start.device)
        else:
            # p_i / L_i on each of trajectory i's slots, 0 (eps) elsewhere; scaled to average 1 over n slots.
            per_step = self._priority * n / length
            first = torch.repeat_interleave(torch.cumsum(length, 0) - length, length)
            step = torch.arange(first.shape[0], device=start.device) - first
            slot = torch.repeat_interleave(start, length) + step
            slot_priority = torch.zeros(n, dtype=torch.float64, device=start.device)
            slot_priority[slot] = torch.repeat_interleave(per_step, length)
        self._slot_priority = slot_priority
        if self._td_factor is not None:
            slot_priority = slot_priority * self._td_factor[:n].to(slot_priority.device)
        super().update_priority(torch.arange(n, device=start.device), slot_priority, storage=storage)
        self._stale = False

    # -- Sampler ---------------------------------------------------------------------------------------
    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict[str, Any]]:
        if not isinstance(storage, TensorStorage):
            raise TypeError("MEPSampler needs a tensor storage (LazyTensorStorage or LazyMemmapStorage)")
        if len(storage) == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        self.calls += 1
        self._maybe_init_from_storage(storage)
        if self._stale or self._fit_due():
            self._refresh(storage)
        index, info = super().sample(storage, batch_size)
        if self._beta == 0:  # all ones: no importance weights, as the reference
            info.pop("priority_weight", None)
        else:
            info["priority_weight"] = info["priority_weight"].float()
        if self.relabel is not None:
            info.update(self.relabel(storage, index))
        return index, info

    def priorities(self) -> tuple[torch.Tensor | None, torch.Tensor | None]:
        """``(q, p)`` of the trajectories at the last refresh (in :meth:`trajectories` order): their surprises
        (Eq. 31) and sampling probabilities; ``p`` is ``None`` while sampling is uniform."""
        return self._q, self._priority

    def metrics(self) -> dict[str, float]:
        out = {"mep_fits": float(self.fits), "mep_failed_fits": float(self.failed_fits)}
        if self.model is not None:
            out["mep_converged"] = float(self.model.converged_)
        if self._priority is not None:
            out["mep_trajectories"] = float(self._priority.numel())
            out["mep_max_priority_ratio"] = float(self._priority.max() * self._priority.numel())
        return out

    # -- state -----------------------------------------------------------------------------------------
    def _empty(self) -> None:
        super()._empty()
        self._scored_episode = torch.zeros(0, dtype=torch.long)
        self._scored_q = torch.zeros(0, dtype=torch.float64)
        self._priority = self._q = None
        self._slot_priority = self._td_factor = None
        self._td_max = 1.0
        self._stale = True

    def state_dict(self) -> dict[str, Any]:
        return {
            "model": self.model,  # the fitted scikit-learn estimator (pickled)
            "episode_length": self.episode_length,
            "env_steps": self.env_steps,
            "fit_period": self._fit_period,
            "offset": self._offset,
            "scale": self._scale,
            "calls": self.calls,
            "fits": self.fits,
            "failed_fits": self.failed_fits,
            "scored_episode": self._scored_episode.cpu(),
            "scored_q": self._scored_q.cpu(),
            "td_factor": self._td_factor,
            "td_max": self._td_max,
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.model = state_dict["model"]
        self.episode_length = state_dict["episode_length"]
        self.env_steps = int(state_dict["env_steps"])
        self._fit_period = int(state_dict["fit_period"])
        self._offset = float(state_dict["offset"])
        self._scale = float(state_dict["scale"])
        self.calls = int(state_dict["calls"])
        self.fits = int(state_dict["fits"])
        self.failed_fits = int(state_dict["failed_fits"])
        self._scored_episode = state_dict["scored_episode"]
        self._scored_q = state_dict["scored_q"]
        self._td_factor = state_dict.get("td_factor")  # state from before TD-error factors has none
        self._td_max = float(state_dict.get("td_max", 1.0))
        self._slot_priority = None
        self._priority = self._q = None
        self._stale = True

    def dumps(self, path: str | Path) -> None:
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        torch.save(self.state_dict(), path / MEP_FILE)

    def loads(self, path: str | Path) -> None:
        self.load_state_dict(torch.load(Path(path) / MEP_FILE, weights_only=False))

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(episode_length={self.episode_length}, fit_every={self.fit_every} env "
            f"steps, fits={self.fits}, rank_method={self.rank_method!r})"
        )
