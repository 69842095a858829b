"""The MEP baseline's trajectory-prioritised replay Sampler (appendix C, "MEP", Eqs. 30-32).

MEP (Zhao et al., 2019) fits a Gaussian mixture (3 components) to trajectories of achieved goals
``tau = [g'_0; ...; g'_T]`` and replays trajectories of low likelihood more often: with
``c = min_j -log p(tau_j)``,

    ``q(tau_i) = (-log p(tau_i) - c) / sum_n (-log p(tau_n) - c)``                       (Eq. 31)
    ``qbar(tau_i) = rank(q(tau_i)) / sum_n rank(q(tau_n))``                              (Eq. 32)

A transition is sampled by drawing a trajectory with probability ``qbar`` and then one of its steps uniformly.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import torch
from tensordict import NestedKey
from tensordict.utils import unravel_key
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage, TensorStorage

from torchrl_mega.density import GaussianMixtureDensity
from torchrl_mega.replay.writer import EPISODE_KEY, STEP_KEY, STEPS_LEFT_KEY

__all__ = ["MEPSampler", "mep_priorities", "rank"]

RANK_METHODS = ("dense", "average", "ordinal", "min")
Relabel = Callable[[Storage, torch.Tensor], dict[str, Any]]


def rank(x: torch.Tensor, method: str = "dense") -> torch.Tensor:
    """1-based ranks of a 1-D tensor, ties handled like ``scipy.stats.rankdata(x, method)``.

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


def mep_priorities(nll: torch.Tensor, method: str = "dense") -> tuple[torch.Tensor, torch.Tensor]:
    """``(q, qbar)`` of Eqs. 31-32 from trajectories' negative log-likelihoods ``[M]``.

    If all likelihoods are equal, ``q`` is uniform (Eq. 31 is 0 / 0 there).

    Example:
        >>> import torch
        >>> q, qbar = mep_priorities(torch.tensor([5.0, 2.0, 9.0, 3.0]))
        >>> [round(v, 4) for v in q.tolist()], qbar.tolist()
        ([0.2727, 0.0, 0.6364, 0.0909], [0.3, 0.1, 0.4, 0.2])
    """
    nll = nll.to(torch.float64)
    shifted = nll - nll.min()
    total = shifted.sum()
    q = shifted / total if bool(total > 0) else torch.full_like(nll, 1.0 / nll.shape[0])
    ranks = rank(q, method)
    return q, ranks / ranks.sum()


class MEPSampler(Sampler):
    """Samples transitions by trajectory, trajectories prioritised by the rank of their surprise (MEP).

    Needs the episode bookkeeping of :class:`~torchrl_mega.replay.RFAABWriter` (``"episode"``,
    ``"episode_step"``, ``"episode_steps_left"``): a stored trajectory is a run of slots from a step-0 slot to
    its last step, all of one episode (the surviving tail of an episode partly overwritten by a wrapped writer
    has no step-0 slot and is not replayed). Its feature vector is the concatenation of its achieved goals
    ``g'_0 .. g'_T`` (``achieved_goal`` at every step and ``("next", achieved_goal)`` of the last), padded to
    ``episode_length + 1`` goals by repeating the final one for shorter (terminated) episodes.

    Every ``fit_every`` calls of :meth:`sample` (one per optimisation step) a
    :class:`~torchrl_mega.density.GaussianMixtureDensity` with ``n_components`` (3) full-covariance
    components is refitted by EM on up to ``fit_trajectories`` stored trajectories (drawn without
    replacement; all if ``None``) and every stored trajectory is rescored; trajectories stored between fits
    are scored with the current mixture when first seen. Priorities follow Eqs. 31-32 over all currently
    stored trajectories. Until ``min_trajectories`` are stored, or while no fit succeeded, transitions are
    drawn uniformly. A failed fit (an ill-conditioned covariance) keeps the previous mixture.

    Relabeling is not this class's business: pass ``relabel(storage, index) -> info`` (e.g. a relabeling
    sampler's method that relabels given indices) to return relabeled goals and rewards in the info dict,
    which :class:`~torchrl.data.TensorDictReplayBuffer` writes into the batch.

    Args:
        episode_length: ``T``, the length of full episodes (feature size ``(T + 1) * G``). ``None``: the
            longest stored episode at the first fit.

    Keyword Args:
        achieved_goal_key: Defaults to ``"achieved_goal"``.
        n_components: mixture components (MEP: 3).
        fit_every: :meth:`sample` calls between refits. Defaults to 100.
        fit_trajectories: trajectories per fit (``None``: all). Defaults to 10,000.
        min_trajectories: stored trajectories needed before prioritising. Defaults to 10.
        rank_method: ties in Eq. 32, as ``scipy.stats.rankdata``: ``"dense"`` (the reference code's
            default), ``"average"``, ``"min"``, ``"ordinal"``.
        reg_covar, max_iter, tol: of the mixture's EM.
        relabel: optional ``(storage, index) -> info`` applied to the sampled indices.
        dtype: dtype of the features and the mixture (float64: float32 Cholesky factorisations of nearly
            singular ~100-dimensional covariances fail).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl_mega.replay import RFAABWriter
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1000), writer=RFAABWriter(),
        ...     sampler=MEPSampler(5, fit_every=10), batch_size=32)
        >>> for _ in range(20):
        ...     ag = torch.randn(6, 2).cumsum(0)
        ...     done = torch.zeros(5, 1, dtype=torch.bool); done[-1] = True
        ...     _ = rb.extend(TensorDict({"achieved_goal": ag[:-1], ("next", "achieved_goal"): ag[1:],
        ...         ("next", "done"): done}, [5]))
        >>> rb.sample()["achieved_goal"].shape
        torch.Size([32, 2])
        >>> rb.sampler.priorities()[1].shape
        torch.Size([20])
    """

    def __init__(
        self,
        episode_length: int | None = None,
        *,
        achieved_goal_key: NestedKey = "achieved_goal",
        n_components: int = 3,
        fit_every: int = 100,
        fit_trajectories: int | None = 10_000,
        min_trajectories: int = 10,
        rank_method: str = "dense",
        reg_covar: float = 1e-6,
        max_iter: int = 100,
        tol: float = 1e-3,
        relabel: Relabel | None = None,
        dtype: torch.dtype = torch.float64,
    ) -> None:
        super().__init__()
        if fit_every < 1:
            raise ValueError(f"fit_every must be positive, got {fit_every}")
        if rank_method not in RANK_METHODS:
            raise ValueError(f"rank_method must be one of {RANK_METHODS}, got {rank_method!r}")
        self.episode_length = None if episode_length is None else int(episode_length)
        self.achieved_goal_key = unravel_key(achieved_goal_key)
        self.next_achieved_key = unravel_key(("next", achieved_goal_key))
        self.fit_every = int(fit_every)
        self.fit_trajectories = None if fit_trajectories is None else int(fit_trajectories)
        self.min_trajectories = max(int(min_trajectories), int(n_components))
        self.rank_method = rank_method
        self.relabel = relabel
        self.dtype = dtype
        self.model = GaussianMixtureDensity(
            n_components=n_components, reg_covar=reg_covar, max_iter=max_iter, tol=tol
        )
        self.calls = 0
        self.fits = 0
        self.failed_fits = 0
        # Scores of the trajectories seen so far, by episode id (sorted), from the current mixture.
        self._scored_episode = torch.zeros(0, dtype=torch.long)
        self._scored_nll = torch.zeros(0, dtype=torch.float64)
        # The table of the last call: trajectory start slots, lengths, episode ids and priorities.
        self._start = torch.zeros(0, dtype=torch.long)
        self._length = torch.zeros(0, dtype=torch.long)
        self._episode = torch.zeros(0, dtype=torch.long)
        self._priority: torch.Tensor | None = None
        self._q: torch.Tensor | None = None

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
        """``[M, (T + 1) * G]`` concatenated achieved goals ``g'_0 .. g'_T`` of the given trajectories."""
        data = storage._storage
        horizon = self.episode_length if self.episode_length is not None else int(length.max())
        pos = torch.arange(horizon + 1, device=start.device)
        last = start + length - 1
        slot = torch.minimum(start[:, None] + pos[None], last[:, None])
        goals = data.get(self.achieved_goal_key)[slot].to(self.dtype)  # [M, T + 1, G]
        final = data.get(self.next_achieved_key)[last].to(self.dtype)  # [M, G]
        # g'_j for j >= length is the final achieved goal (the padding of shorter episodes).
        beyond = pos[None] >= length[:, None]
        goals = torch.where(beyond.unsqueeze(-1), final.unsqueeze(1), goals)
        return goals.reshape(goals.shape[0], -1)

    def _score(self, storage: TensorStorage, start: torch.Tensor, length: torch.Tensor) -> torch.Tensor:
        out = torch.empty(start.shape[0], dtype=torch.float64, device=start.device)
        chunk = 4096
        for i in range(0, start.shape[0], chunk):
            x = self.features(storage, start[i : i + chunk], length[i : i + chunk])
            out[i : i + chunk] = -self.model.log_prob(x).to(torch.float64)
        return out

    def _fit(self, storage: TensorStorage, start: torch.Tensor, length: torch.Tensor) -> bool:
        if self.episode_length is None:
            self.episode_length = int(length.max())
        subset = (
            start.shape[0] if self.fit_trajectories is None else min(self.fit_trajectories, start.shape[0])
        )
        pick = torch.randperm(start.shape[0], device=start.device)[:subset]
        try:
            self.model.fit(self.features(storage, start[pick], length[pick]))
        except ValueError:
            self.failed_fits += 1
            return False
        self.fits += 1
        return True

    def _refresh(self, storage: TensorStorage) -> None:
        start, length, episode = self.trajectories(storage)
        self._start, self._length, self._episode = start, length, episode
        self._priority = self._q = None
        if start.shape[0] < self.min_trajectories:
            return
        refit = (self.calls - 1) % self.fit_every == 0 or not self.model.fitted
        if refit and self._fit(storage, start, length):
            nll = self._score(storage, start, length)
        elif self.model.fitted:
            nll = self._lookup(storage, start, length, episode)
        else:
            return
        order = torch.argsort(episode)
        self._scored_episode, self._scored_nll = episode[order], nll[order]
        self._q, self._priority = mep_priorities(nll, self.rank_method)

    def _lookup(
        self, storage: TensorStorage, start: torch.Tensor, length: torch.Tensor, episode: torch.Tensor
    ) -> torch.Tensor:
        nll = torch.empty(start.shape[0], dtype=torch.float64, device=start.device)
        known = self._scored_episode.to(episode.device)
        if known.numel():
            pos = torch.searchsorted(known, episode).clamp_max(known.numel() - 1)
            hit = known[pos] == episode
            nll[hit] = self._scored_nll.to(episode.device)[pos[hit]]
        else:
            hit = torch.zeros_like(episode, dtype=torch.bool)
        new = (~hit).nonzero().squeeze(-1)
        if new.numel():
            nll[new] = self._score(storage, start[new], length[new])
        return nll

    # -- Sampler ---------------------------------------------------------------------------------------
    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict[str, Any]]:
        if not isinstance(storage, TensorStorage):
            raise TypeError("MEPSampler needs a tensor storage (LazyTensorStorage or LazyMemmapStorage)")
        n = len(storage)
        if n == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        self.calls += 1
        self._refresh(storage)
        device = self._start.device
        if self._priority is None:
            index = torch.randint(n, (batch_size,), device=device)
        else:
            trajectory = torch.multinomial(self._priority, batch_size, replacement=True)
            offset = (torch.rand(batch_size, device=device) * self._length[trajectory]).long()
            offset = torch.minimum(offset, self._length[trajectory] - 1)
            index = self._start[trajectory] + offset
        info = self.relabel(storage, index) if self.relabel is not None else {}
        return index, info

    def priorities(self) -> tuple[torch.Tensor, torch.Tensor] | tuple[None, None]:
        """``(q, qbar)`` (Eqs. 31-32) of the trajectories of the last :meth:`sample` call, in the order of
        :meth:`trajectories`; ``(None, None)`` while sampling is uniform."""
        return self._q, self._priority

    def metrics(self) -> dict[str, float]:
        out = {"mep_fits": float(self.fits), "mep_failed_fits": float(self.failed_fits)}
        if self._priority is not None:
            out["mep_trajectories"] = float(self._priority.numel())
            out["mep_max_priority_ratio"] = float(self._priority.max() * self._priority.numel())
        return out

    # -- state -----------------------------------------------------------------------------------------
    def _empty(self) -> None:
        self._scored_episode = torch.zeros(0, dtype=torch.long)
        self._scored_nll = torch.zeros(0, dtype=torch.float64)
        self._priority = self._q = None

    def state_dict(self) -> dict[str, Any]:
        return {
            "model": self.model.state_dict(),
            "episode_length": self.episode_length,
            "calls": self.calls,
            "fits": self.fits,
            "failed_fits": self.failed_fits,
            "scored_episode": self._scored_episode.cpu(),
            "scored_nll": self._scored_nll.cpu(),
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.model.load_state_dict(state_dict["model"])
        self.episode_length = state_dict["episode_length"]
        self.calls = int(state_dict["calls"])
        self.fits = int(state_dict["fits"])
        self.failed_fits = int(state_dict["failed_fits"])
        self._scored_episode = state_dict["scored_episode"]
        self._scored_nll = state_dict["scored_nll"]
        self._priority = self._q = None

    def dumps(self, path: str | Path) -> None:
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        torch.save(self.state_dict(), path / "mep_sampler.pt")

    def loads(self, path: str | Path) -> None:
        self.load_state_dict(torch.load(Path(path) / "mep_sampler.pt", weights_only=False))

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(episode_length={self.episode_length}, fit_every={self.fit_every}, "
            f"fits={self.fits}, rank_method={self.rank_method!r})"
        )
