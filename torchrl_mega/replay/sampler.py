"""The rfaab relabeling Sampler (appendix C, "Goal Relabeling"), on top of any TorchRL sampler."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch
from tensordict import NestedKey
from tensordict.utils import unravel_key
from torchrl.data.replay_buffers.samplers import PrioritizedSampler, RandomSampler, Sampler
from torchrl.data.replay_buffers.storages import Storage, TensorStorage

from torchrl_mega.envs.goal_env import (
    MissingEntryError,
    check_reward_fn,
    check_sparse_reward,
    require_entries,
)
from torchrl_mega.keys import GoalKeys, resolve
from torchrl_mega.replay.ratios import GROUPS, RFAABRatios
from torchrl_mega.replay.writer import STEPS_LEFT_KEY

RewardFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
GROUP_KEY = "rfaab_group"
INNER_DIR = "inner"  # where dumps() puts the inner sampler's files


class RFAABSampler(Sampler):
    """Relabels the goals of the transitions another sampler draws, with the rfaab strategy.

    The indices come from ``sampler`` (uniform by default; e.g. TorchRL's ``PrioritizedSampler`` or
    ``SliceSampler``, or :class:`~torchrl_mega.replay.MEPSampler`). One categorical draw per row then splits
    the batch into Real / Future / Actual / Achieved / Behavioural with the configured ratios:

    - real: keep the stored goal (the goal the policy pursued);
    - future: the achieved goal ``k = round(U * steps_left)`` transitions later in the same episode, i.e.
      one of ``ag_{t+1} .. ag_T`` (needs the bookkeeping of :class:`RFAABWriter`);
    - actual / achieved / behavioural: a desired / achieved / behavioural goal drawn uniformly from all
      stored transitions (not from the same episode).

    Every reward is then recomputed from ``(("next", achieved_goal), goal)`` with ``reward_fn``. The
    relabeled goal, reward and termination flags are returned in the info dict, merged over the inner
    sampler's (e.g. ``"priority_weight"``), which :class:`~torchrl.data.TensorDictReplayBuffer` writes into
    the sampled batch. Where the inner sampler truncates (``("next", "truncated")``, e.g. at a slice end),
    ``done`` stays set so that multi-step estimators stop there.

    Everything the buffer and writers call on a sampler (``extend``, ``add``, ``mark_update``,
    ``update_priority``, ``can_sample``, ``ran_out``, ``_empty``, the RNG, ...) is forwarded to ``sampler``,
    so ``rb.update_priority(batch["index"], priority)`` reaches a prioritized inner sampler. Around a
    ``PrioritizedSampler`` (or an :class:`~torchrl_mega.replay.MEPSampler`) the relabeling sampler is itself
    one for TorchRL (``isinstance(sampler, PrioritizedSampler)``), so TorchRL's idiom
    ``batch["td_error"] = ...; rb.update_tensordict_priority(batch)`` works as with the bare sampler.

    ``reward_fn`` must give ``success_reward`` (0) for an achieved goal and ``success_reward - 1`` (-1) for a
    missed one, as a torch tensor: the first sample checks it (a 0 / 1 reward is a one-line error, not
    "always terminal"; so is a NumPy array); a function that cannot be called with two arguments (gymnasium's
    ``compute_reward(achieved, desired, info)``) is refused when the sampler is built.

    Args:
        ratios: an :class:`RFAABRatios`, a name such as ``"rfaab_1_4_3_1_1"`` or ``"future_4"``, or five
            numbers.
        reward_fn: maps ``(achieved_goal [B, G], goal [B, G])`` to rewards ``[B]`` or ``[B, 1]``, e.g. a
            :class:`~torchrl_mega.envs.GoalEnvReward` around the env's vectorised ``compute_reward``.

    Keyword Args:
        sampler: draws the indices to relabel, any TorchRL sampler over a 1-D storage. Defaults to a
            ``RandomSampler`` (uniform).
        keys: the goal-env key layout; the per-key arguments below, where given, win over it.
        goal_key: the goal slot the networks read and relabeling rewrites. Defaults to the layout's
            ``desired_goal``.
        achieved_goal_key: the achieved-goal entry; its ``"next"`` value is the goal reached by the
            transition. Defaults to the layout's ``achieved_goal``.
        actual_goal_key: where the environment's own desired goal is stored; falls back to ``goal_key`` if the
            storage has no such entry (e.g. no goal-selection transform). Defaults to the layout's
            ``env_goal``.
        behavioural_goal_key: the goal the policy pursued. Defaults to ``goal_key``.
        reward_key, done_key, terminated_key: entries written under ``"next"``. Default to the layout's.
        terminate_on_success: "first visit success": a transition whose recomputed reward is the success
            reward ends bootstrapping (mazes). If ``False`` nothing is terminal ("never done", Fetch).
        success_reward: the reward of an achieved goal in the sparse -1 / 0 scheme. Defaults to ``0.0``.
        future_only: relabel the whole batch with future goals (the paper's warm-up for the first 25k steps).
            A plain attribute the training loop flips.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, PrioritizedSampler, TensorDictReplayBuffer
        >>> from torchrl_mega.replay import RFAABWriter
        >>> reward_fn = lambda ag, g: -((ag - g).norm(dim=-1) > 0.1).float()
        >>> sampler = RFAABSampler("rfaab_1_4_3_1_1", reward_fn,
        ...     sampler=PrioritizedSampler(1000, alpha=0.7, beta=0.5))
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(1000), writer=RFAABWriter(),
        ...     sampler=sampler, batch_size=64)
        >>> T = 10
        >>> done = torch.zeros(T, 1, dtype=torch.bool); done[-1] = True
        >>> ag = torch.randn(T, 2)
        >>> index = rb.extend(TensorDict({"achieved_goal": ag, "desired_goal": torch.zeros(T, 2),
        ...     "next": {"achieved_goal": ag + 1, "desired_goal": torch.zeros(T, 2), "done": done,
        ...              "reward": torch.zeros(T, 1)}}, [T]))
        >>> rb.update_priority(index, torch.rand(T))
        >>> batch = rb.sample()
        >>> batch["desired_goal"].shape, batch["next", "reward"].shape, batch["priority_weight"].shape
        (torch.Size([64, 2]), torch.Size([64, 1]), torch.Size([64]))
    """

    def __init__(
        self,
        ratios: RFAABRatios | str | Sequence[float] = "rfaab_1_4_3_1_1",
        reward_fn: RewardFn | None = None,
        *,
        sampler: Sampler | None = None,
        keys: GoalKeys | None = None,
        goal_key: NestedKey | None = None,
        achieved_goal_key: NestedKey | None = None,
        actual_goal_key: NestedKey | None = None,
        behavioural_goal_key: NestedKey | None = None,
        reward_key: NestedKey | None = None,
        done_key: NestedKey | None = None,
        terminated_key: NestedKey | None = None,
        terminate_on_success: bool = False,
        success_reward: float = 0.0,
        future_only: bool = False,
    ) -> None:
        super().__init__()
        if callable(ratios):  # RFAABSampler(reward_fn): the function landed in the ratios' place
            raise TypeError(
                "RFAABSampler(ratios, reward_fn) got a function as its ratios: pass the ratios first, e.g. "
                'RFAABSampler("rfaab_1_4_3_1_1", reward_fn), or reward_fn=... alone for the default ratios'
            )
        if reward_fn is None:
            raise ValueError("RFAABSampler needs a reward_fn(achieved_goal, goal) to recompute rewards")
        check_reward_fn("RFAABSampler", reward_fn)
        self._checked: tuple[int, bool] | None = None  # (id of the storage checked, reward_fn checked)
        if sampler is not None and not isinstance(sampler, Sampler):
            raise TypeError(f"sampler must be a torchrl Sampler, got {type(sampler).__name__}")
        self.sampler = RandomSampler() if sampler is None else sampler
        if isinstance(ratios, (str, RFAABRatios)):
            self.ratios = RFAABRatios.parse(ratios)
        else:
            self.ratios = RFAABRatios(*ratios)
        self.reward_fn = reward_fn
        self.goal_key = resolve(keys, "desired_goal", goal_key)
        self.next_achieved_key = unravel_key(("next", resolve(keys, "achieved_goal", achieved_goal_key)))
        self.actual_goal_key = resolve(keys, "env_goal", actual_goal_key)
        self.behavioural_goal_key = unravel_key(behavioural_goal_key or self.goal_key)
        self.reward_key = unravel_key(("next", resolve(keys, "reward", reward_key)))
        self.done_key = unravel_key(("next", resolve(keys, "done", done_key)))
        self.terminated_key = unravel_key(("next", resolve(keys, "terminated", terminated_key)))
        # TorchRL's samplers mark where they cut a trajectory (SliceSampler: the slice ends) next to "done".
        self.truncated_key = unravel_key((*self.done_key[:-1], "truncated"))
        self.terminate_on_success = terminate_on_success
        self.success_reward = success_reward
        self.future_only = future_only
        self._probs = torch.tensor(self.ratios.probs())
        self._future_probs = torch.tensor([0.0, 1.0, 0.0, 0.0, 0.0])

    def __new__(cls, *args: Any, sampler: Sampler | None = None, **kwargs: Any) -> RFAABSampler:
        # Around a prioritized sampler, TorchRL's buffers must see a PrioritizedSampler (their
        # update_tensordict_priority checks the type): the subclass registered as one.
        if cls is RFAABSampler and isinstance(sampler, PrioritizedSampler):
            cls = _PrioritizedRFAABSampler
        return super().__new__(cls)

    # -- sampling ------------------------------------------------------------------------------------------
    def _check_storage(self, storage: TensorStorage) -> None:
        """Once per storage: the entries relabeling reads are there (a component built without the
        pipeline's ``keys=`` would otherwise fail deep inside with a ``NoneType`` error)."""
        checked = self.__dict__.get("_checked")
        if checked is not None and checked[0] == id(storage):
            return
        stored = storage._storage
        require_entries(
            "RFAABSampler",
            stored,
            {"goal_key": self.goal_key, "achieved_goal_key": self.next_achieved_key},
        )
        if (self.ratios.future > 0 or self.future_only) and STEPS_LEFT_KEY not in stored.keys():
            raise MissingEntryError(
                f"RFAABSampler: the buffer stores no {STEPS_LEFT_KEY!r} bookkeeping for future goals: build "
                "it with writer=RFAABWriter()"
            )
        self._checked = (id(storage), bool(checked and checked[1]))

    def sample(self, storage: Storage, batch_size: int) -> tuple[Any, dict[str, Any]]:
        if not isinstance(storage, TensorStorage) or storage.ndim != 1:
            raise TypeError(
                "RFAABSampler needs a 1-D tensor storage (LazyTensorStorage or LazyMemmapStorage)"
            )
        if len(storage) == 0:
            raise RuntimeError(
                "RFAABSampler: the replay buffer holds no transition yet: RFAABWriter stores an episode's "
                "transitions when the episode ends (done), and rb.writer.pending_transitions counts those "
                "still waiting; sample once the first episodes have ended"
            )
        self._check_storage(storage)
        index, info = self.sampler.sample(storage, batch_size)
        # Slice samplers return a 1-tuple of indices; their "batch_time" layout a [slices, time] index.
        flat = index[0] if isinstance(index, tuple) else index
        shape = flat.shape
        device = storage._storage.device or flat.device
        relabeled = self.relabel(storage, flat.reshape(-1).to(device))
        truncated = info.get(self.truncated_key)
        info = dict(info)
        for key, value in relabeled.items():
            info[key] = value.reshape(*shape, *value.shape[1:])
        if truncated is not None:
            info[self.done_key] = info[self.done_key] | truncated.to(device, torch.bool)
        return index, info

    def relabel(self, storage: Storage, index: torch.Tensor) -> dict[str, Any]:
        """The rfaab goals, rewards and terminal flags of the stored transitions ``index`` ``[B]``, as an info
        dict. :meth:`sample` calls it on the inner sampler's indices."""
        data = storage._storage
        n = len(storage)
        batch_size = index.shape[0]
        device = index.device
        probs = (self._future_probs if self.future_only else self._probs).to(device)
        group = torch.multinomial(probs, batch_size, replacement=True, generator=self._rng)

        def field(key: NestedKey, idx: torch.Tensor) -> torch.Tensor:
            return data.get(key)[idx]

        goal = field(self.goal_key, index)
        next_achieved = field(self.next_achieved_key, index)

        rows = (group == 1).nonzero().squeeze(-1)  # future
        if rows.numel():
            steps_left = field(STEPS_LEFT_KEY, index[rows]).squeeze(-1)
            u = torch.rand(rows.numel(), device=device, generator=self._rng)
            offset = torch.round(u * steps_left).long()
            goal[rows] = data.get(self.next_achieved_key)[index[rows] + offset].to(goal.dtype)
        actual_key = self.actual_goal_key if self.actual_goal_key in data.keys(True) else self.goal_key
        for g, key in ((2, actual_key), (3, self.next_achieved_key), (4, self.behavioural_goal_key)):
            rows = (group == g).nonzero().squeeze(-1)
            if rows.numel():
                source = torch.randint(n, (rows.numel(),), device=device, generator=self._rng)
                goal[rows] = field(key, source).to(goal.dtype)

        reward = self.reward_fn(next_achieved, goal)
        checked = self.__dict__.get("_checked")
        if not (checked and checked[1]):
            check_sparse_reward(self.reward_fn, next_achieved, goal, reward, self.success_reward)
            self._checked = (checked[0] if checked else -1, True)
        reward = reward.to(goal.dtype).reshape(batch_size, 1)
        if self.terminate_on_success:
            terminated = reward >= self.success_reward
        else:
            terminated = torch.zeros(batch_size, 1, dtype=torch.bool, device=device)
        return {
            self.goal_key: goal,
            unravel_key(("next", self.goal_key)): goal,
            self.reward_key: reward,
            self.terminated_key: terminated,
            # done follows terminated: a time-limit truncation must not stop bootstrapping.
            self.done_key: terminated,
            GROUP_KEY: group,
        }

    def group_names(self) -> tuple[str, ...]:
        return GROUPS

    # -- what the buffer and the writers call: the inner sampler's business ----------------------------------
    @property
    def _rng(self) -> torch.Generator | None:
        return self.__dict__.get("_generator")

    @_rng.setter
    def _rng(self, generator: torch.Generator | None) -> None:
        self.__dict__["_generator"] = generator
        self.sampler._rng = generator

    def add(self, index: int | torch.Tensor) -> None:
        self.sampler.add(index)

    def extend(self, index: torch.Tensor) -> None:
        self.sampler.extend(index)

    def mark_update(self, index: int | torch.Tensor, *, storage: Storage | None = None) -> None:
        self.sampler.mark_update(index, storage=storage)

    def update_priority(
        self,
        index: int | torch.Tensor,
        priority: float | torch.Tensor,
        *,
        storage: Storage | None = None,
    ) -> dict | None:
        return self.sampler.update_priority(index, priority, storage=storage)

    @property
    def default_priority(self) -> float | torch.Tensor:
        return self.sampler.default_priority

    def can_sample(self, storage: Storage, batch_size: int) -> bool:
        return self.sampler.can_sample(storage, batch_size)

    def _sampleable_count(self, storage: Storage, batch_size: int) -> int | torch.Tensor:
        return self.sampler._sampleable_count(storage, batch_size)

    def _set_sample_names(self, data):
        return self.sampler._set_sample_names(data)

    @property
    def ran_out(self) -> bool:
        return self.sampler.ran_out

    @ran_out.setter
    def ran_out(self, value: bool) -> None:
        self.sampler.ran_out = value

    @property
    def _remaining_batches(self) -> int:
        return self.sampler._remaining_batches

    @property
    def requires_shared_state(self) -> bool:
        """The inner sampler's ``requires_shared_state``."""
        return self.sampler.requires_shared_state

    def __getattr__(self, name: str) -> Any:
        # Anything else (drop_last, reduction, an MEPSampler's fits...) is the inner sampler's. Only reached
        # for missing attributes; "sampler" itself is missing while unpickling.
        if name == "sampler" or name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.sampler, name)

    # -- state ---------------------------------------------------------------------------------------------
    def _empty(self) -> None:
        self.sampler._empty()

    def state_dict(self) -> dict[str, Any]:
        return {"future_only": self.future_only, "sampler": self.sampler.state_dict()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.future_only = bool(state_dict.get("future_only", self.future_only))
        if "sampler" in state_dict:  # state dicts from before relabeling composed have none
            self.sampler.load_state_dict(state_dict["sampler"])

    def dumps(self, path: str | Path) -> None:
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        with open(path / "sampler_metadata.json", "w") as f:
            json.dump({"future_only": self.future_only}, f)
        self.sampler.dumps(path / INNER_DIR)

    def loads(self, path: str | Path) -> None:
        path = Path(path)
        file = path / "sampler_metadata.json"
        if file.exists():  # buffers dumped before the sampler saved its state have none
            with open(file) as f:
                self.future_only = bool(json.load(f).get("future_only", self.future_only))
        # Dumps from before relabeling composed have no inner folder: a uniform sampler saved nothing, and a
        # bare MEPSampler's files lie in ``path`` itself.
        inner = path / INNER_DIR
        self.sampler.loads(inner if inner.is_dir() else path)

    def __repr__(self) -> str:
        return f"RFAABSampler({self.ratios.name}, sampler={self.sampler!r}, future_only={self.future_only})"


class _PrioritizedRFAABSampler(RFAABSampler):
    """What ``RFAABSampler(..., sampler=<a PrioritizedSampler>)`` builds: the same sampler, which TorchRL's
    buffers take for a ``PrioritizedSampler`` (everything they call on one is forwarded to the inner one)."""


PrioritizedSampler.register(_PrioritizedRFAABSampler)
