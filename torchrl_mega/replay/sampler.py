"""The rfaab relabeling Sampler (appendix C, "Goal Relabeling")."""

from __future__ import annotations

import json
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import torch
from tensordict import NestedKey
from tensordict.utils import unravel_key
from torchrl.data.replay_buffers.samplers import Sampler
from torchrl.data.replay_buffers.storages import Storage, TensorStorage

from torchrl_mega.replay.ratios import GROUPS, RFAABRatios
from torchrl_mega.replay.writer import STEPS_LEFT_KEY

RewardFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
GROUP_KEY = "rfaab_group"


class RFAABSampler(Sampler):
    """Samples transitions uniformly and relabels their goals with the rfaab strategy.

    One categorical draw per row (i.e. one multinomial draw of the group sizes) splits the batch into
    Real / Future / Actual / Achieved / Behavioural with the configured ratios:

    - real: keep the stored goal (the goal the policy pursued);
    - future: the achieved goal ``k = round(U * steps_left)`` transitions later in the same episode, i.e.
      one of ``ag_{t+1} .. ag_T`` (needs the bookkeeping of :class:`RFAABWriter`);
    - actual / achieved / behavioural: a desired / achieved / behavioural goal drawn uniformly from all
      stored transitions (not from the same episode).

    Every reward is then recomputed from ``(("next", achieved_goal_key), goal)`` with ``reward_fn``. The
    relabeled goal, reward and termination flags are returned in the info dict, which
    :class:`~torchrl.data.TensorDictReplayBuffer` writes into the sampled batch (root and ``"next"`` goal).

    Args:
        ratios: an :class:`RFAABRatios`, a name such as ``"rfaab_1_4_3_1_1"`` or ``"future_4"``, or five
            numbers.
        reward_fn: maps ``(achieved_goal [B, G], goal [B, G])`` to rewards ``[B]`` or ``[B, 1]``, e.g. a
            :class:`~torchrl_mega.envs.GoalEnvReward` around the env's vectorised ``compute_reward``.

    Keyword Args:
        goal_key: the goal slot the networks read and relabeling rewrites. Defaults to ``"desired_goal"``.
        achieved_goal_key: the achieved-goal entry; its ``"next"`` value is the goal reached by the
            transition. Defaults to ``"achieved_goal"``.
        actual_goal_key: where the environment's own desired goal is stored; falls back to ``goal_key`` if the
            storage has no such entry (e.g. no goal-selection transform). Defaults to ``"env_goal"``.
        behavioural_goal_key: the goal the policy pursued. Defaults to ``goal_key``.
        terminate_on_success: "first visit success": a transition whose recomputed reward is the success
            reward ends bootstrapping (mazes). If ``False`` nothing is terminal ("never done", Fetch).
        success_reward: the reward of an achieved goal in the sparse -1 / 0 scheme. Defaults to ``0.0``.
        future_only: relabel the whole batch with future goals (the paper's warm-up for the first 25k steps).
            A plain attribute the training loop flips.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> from torchrl_mega.replay import RFAABWriter
        >>> reward_fn = lambda ag, g: -((ag - g).norm(dim=-1) > 0.1).float()
        >>> rb = TensorDictReplayBuffer(
        ...     storage=LazyTensorStorage(1000), writer=RFAABWriter(),
        ...     sampler=RFAABSampler("rfaab_1_4_3_1_1", reward_fn), batch_size=64)
        >>> T = 10
        >>> done = torch.zeros(T, 1, dtype=torch.bool); done[-1] = True
        >>> ag = torch.randn(T, 2)
        >>> _ = rb.extend(TensorDict({"achieved_goal": ag, "desired_goal": torch.zeros(T, 2),
        ...     "next": {"achieved_goal": ag + 1, "desired_goal": torch.zeros(T, 2), "done": done,
        ...              "reward": torch.zeros(T, 1)}}, [T]))
        >>> batch = rb.sample()
        >>> batch["desired_goal"].shape, batch["next", "reward"].shape
        (torch.Size([64, 2]), torch.Size([64, 1]))
    """

    def __init__(
        self,
        ratios: RFAABRatios | str | Sequence[float] = "rfaab_1_4_3_1_1",
        reward_fn: RewardFn | None = None,
        *,
        goal_key: NestedKey = "desired_goal",
        achieved_goal_key: NestedKey = "achieved_goal",
        actual_goal_key: NestedKey = "env_goal",
        behavioural_goal_key: NestedKey | None = None,
        reward_key: NestedKey = "reward",
        done_key: NestedKey = "done",
        terminated_key: NestedKey = "terminated",
        terminate_on_success: bool = False,
        success_reward: float = 0.0,
        future_only: bool = False,
    ) -> None:
        super().__init__()
        if reward_fn is None:
            raise ValueError("RFAABSampler needs a reward_fn(achieved_goal, goal) to recompute rewards")
        if isinstance(ratios, (str, RFAABRatios)):
            self.ratios = RFAABRatios.parse(ratios)
        else:
            self.ratios = RFAABRatios(*ratios)
        self.reward_fn = reward_fn
        self.goal_key = unravel_key(goal_key)
        self.next_achieved_key = unravel_key(("next", achieved_goal_key))
        self.actual_goal_key = unravel_key(actual_goal_key)
        self.behavioural_goal_key = unravel_key(behavioural_goal_key or goal_key)
        self.reward_key = unravel_key(("next", reward_key))
        self.done_key = unravel_key(("next", done_key))
        self.terminated_key = unravel_key(("next", terminated_key))
        self.terminate_on_success = terminate_on_success
        self.success_reward = success_reward
        self.future_only = future_only
        self._probs = torch.tensor(self.ratios.probs())
        self._future_probs = torch.tensor([0.0, 1.0, 0.0, 0.0, 0.0])

    def sample(self, storage: Storage, batch_size: int) -> tuple[torch.Tensor, dict[str, Any]]:
        if not isinstance(storage, TensorStorage):
            raise TypeError("RFAABSampler needs a tensor storage (LazyTensorStorage or LazyMemmapStorage)")
        n = len(storage)
        if n == 0:
            raise RuntimeError("cannot sample from an empty replay buffer")
        device = storage._storage.device or torch.device("cpu")
        index = torch.randint(n, (batch_size,), device=device)
        return index, self.relabel(storage, index)

    def relabel(self, storage: Storage, index: torch.Tensor) -> dict[str, Any]:
        """The rfaab goals, rewards and terminal flags of the stored transitions ``index``, as an info dict.

        Usable on indices drawn by another sampler (e.g. :class:`~torchrl_mega.replay.MEPSampler`)."""
        data = storage._storage
        n = len(storage)
        batch_size = index.shape[0]
        device = index.device
        probs = (self._future_probs if self.future_only else self._probs).to(device)
        group = torch.multinomial(probs, batch_size, replacement=True)

        def field(key: NestedKey, idx: torch.Tensor) -> torch.Tensor:
            return data.get(key)[idx]

        goal = field(self.goal_key, index)
        next_achieved = field(self.next_achieved_key, index)

        rows = (group == 1).nonzero().squeeze(-1)  # future
        if rows.numel():
            steps_left = field(STEPS_LEFT_KEY, index[rows]).squeeze(-1)
            offset = torch.round(torch.rand(rows.numel(), device=device) * steps_left).long()
            goal[rows] = data.get(self.next_achieved_key)[index[rows] + offset].to(goal.dtype)
        actual_key = self.actual_goal_key if self.actual_goal_key in data.keys(True) else self.goal_key
        for g, key in ((2, actual_key), (3, self.next_achieved_key), (4, self.behavioural_goal_key)):
            rows = (group == g).nonzero().squeeze(-1)
            if rows.numel():
                goal[rows] = field(key, torch.randint(n, (rows.numel(),), device=device)).to(goal.dtype)

        reward = self.reward_fn(next_achieved, goal).to(goal.dtype).reshape(batch_size, 1)
        if self.terminate_on_success:
            terminated = reward >= self.success_reward
        else:
            terminated = torch.zeros(batch_size, 1, dtype=torch.bool, device=device)
        info = {
            self.goal_key: goal,
            unravel_key(("next", self.goal_key)): goal,
            self.reward_key: reward,
            self.terminated_key: terminated,
            # done follows terminated: a time-limit truncation must not stop bootstrapping.
            self.done_key: terminated,
            GROUP_KEY: group,
        }
        return info

    def group_names(self) -> tuple[str, ...]:
        return GROUPS

    def _empty(self) -> None:
        pass

    def state_dict(self) -> dict[str, Any]:
        return {"future_only": self.future_only}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.future_only = bool(state_dict.get("future_only", self.future_only))

    def dumps(self, path) -> None:
        path = Path(path)
        path.mkdir(parents=True, exist_ok=True)
        with open(path / "sampler_metadata.json", "w") as f:
            json.dump(self.state_dict(), f)

    def loads(self, path) -> None:
        file = Path(path) / "sampler_metadata.json"
        if file.exists():  # buffers dumped before the sampler saved its state have none
            with open(file) as f:
                self.load_state_dict(json.load(f))

    def __repr__(self) -> str:
        return f"{type(self).__name__}({self.ratios.name}, future_only={self.future_only})"
