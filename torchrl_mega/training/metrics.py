"""Run-level exploration metrics computed from the replay buffer at log time."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import torch
from tensordict import NestedKey
from torchrl.data import ReplayBuffer

from torchrl_mega.keys import GoalKeys, resolve
from torchrl_mega.selection.candidates import next_achieved_key, sample_stored, stored


@torch.no_grad()
def desired_goal_coverage(
    replay: ReplayBuffer,
    reward_fn,
    *,
    num_desired: int = 100,
    num_achieved: int = 10_000,
    keys: GoalKeys | None = None,
    env_goal_key: NestedKey | None = None,
    success_reward: float = 0.0,
) -> float:
    """Fraction of the desired-goal distribution covered by achieved goals.

    ``num_desired`` past desired goals of the environment are drawn from the buffer; one counts as covered
    when at least one of ``num_achieved`` stored achieved goals would have achieved it under the env's own
    reward (so "covered" means "within the success region"). An estimate of how much of the region the
    agent has visited, whatever it pursues.

    Args:
        replay: the replay buffer (over a tensor storage).
        reward_fn: ``(achieved_goal [M, G], goal [M, G]) -> reward [M, 1]``, the env's reward.

    Keyword Args:
        num_desired: desired goals drawn. Defaults to 100.
        num_achieved: achieved goals they are checked against (all stored if fewer). Defaults to 10,000.
        keys: the :class:`~torchrl_mega.keys.GoalKeys` layout the stored keys default from: the env's goals
            at ``keys.env_goal``, the achieved goals at ``keys.next("achieved_goal")``.
        env_goal_key: where the env's desired goals are stored. Defaults to ``keys.env_goal``.
        success_reward: reward of an achieved goal. Defaults to 0.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
        >>> _ = rb.extend(TensorDict({"env_goal": torch.tensor([[0.0], [5.0]]),
        ...     ("next", "achieved_goal"): torch.tensor([[0.01], [1.0]])}, [2]))
        >>> reward = lambda ag, g: -((ag - g).abs().squeeze(-1) > 0.1).float()
        >>> round(desired_goal_coverage(rb, reward, num_desired=1000, num_achieved=50), 1)
        0.5
    """
    if len(replay) == 0:
        return 0.0
    achieved_key = next_achieved_key(keys)
    desired = sample_stored(replay, num_desired, resolve(keys, "env_goal", env_goal_key))
    achieved = stored(replay, achieved_key)
    if achieved.shape[0] > num_achieved:
        achieved = sample_stored(replay, num_achieved, achieved_key)
    n, m = desired.shape[0], achieved.shape[0]
    pairs_g = desired[:, None].expand(n, m, desired.shape[-1]).reshape(n * m, -1)
    pairs_a = achieved[None].expand(n, m, achieved.shape[-1]).reshape(n * m, -1)
    success = reward_fn(pairs_a, pairs_g).reshape(n, m) >= success_reward
    return float(success.any(-1).float().mean())


POINTMAZE_ID = "torchrl_mega/PointMaze-v0"


class CellsReached:
    """PointMaze: how many of the maze's 100 cells the stored achieved goals have reached so far, and the
    entropy of their spread over the cells.

    ``cell_entropy`` is the discrete entropy (nats, at most ln 100 = 4.61) of the stored achieved goals'
    histogram over the cells: the same measure for every method, whatever density model (if any) its
    selector fits, so that it compares exploration across selectors (the paper's "lower achieved goal
    entropy" of the baselines, appendix C), where each selector's own ``ag_entropy`` does not.

    Counted incrementally: each call reads only the transitions stored since the previous one (all of them
    on the first call, e.g. after ``resume=``), so logging it costs a few microseconds per new transition.
    Once the buffer is full its ring overwrites old slots in place, so every call then reads all stored
    goals; cells once reached stay counted. The count equals
    :func:`torchrl_mega.plotting.cells_reached_curve` on the same goals, without reading a checkpoint.

    Args:
        key: the stored achieved goal. Defaults to ``keys.next("achieved_goal")``.
        keys: the :class:`~torchrl_mega.keys.GoalKeys` layout the key defaults from.

    Example:
        >>> from tensordict import TensorDict
        >>> from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
        >>> rb = TensorDictReplayBuffer(storage=LazyTensorStorage(10))
        >>> cells = CellsReached()
        >>> goals = torch.tensor([[0.0, 0.0], [0.2, 0.1]])  # one cell
        >>> _ = rb.extend(TensorDict({("next", "achieved_goal"): goals}, [2]))
        >>> cells(rb)
        {'cells_reached': 1.0, 'cell_entropy': 0.0}
        >>> _ = rb.extend(TensorDict({("next", "achieved_goal"): torch.tensor([[3.0, 4.0]])}, [1]))
        >>> cells(rb)  # two goals in one cell, one in another
        {'cells_reached': 2.0, 'cell_entropy': 0.6365141682948128}
    """

    def __init__(self, key: NestedKey | None = None, keys: GoalKeys | None = None) -> None:
        from torchrl_mega.envs.pointmaze import MAZE_SIZE

        self.key = next_achieved_key(keys, key)
        self.reached = torch.zeros(MAZE_SIZE * MAZE_SIZE, dtype=torch.bool)
        self.counts = torch.zeros(MAZE_SIZE * MAZE_SIZE, dtype=torch.long)  # stored goals per cell
        self._seen = 0

    @torch.no_grad()
    def __call__(self, replay: ReplayBuffer) -> dict[str, float]:
        from torchrl_mega.envs.pointmaze import cell_of

        n = len(replay)
        if n:
            full = n >= replay.storage.max_size  # the ring overwrites slots: new goals can be anywhere
            start = 0 if full or n < self._seen else self._seen
            if start == 0:
                self.counts.zero_()
            new = stored(replay, self.key)[start:n]
            cells = cell_of(new.reshape(-1, new.shape[-1])).cpu()
            self.counts += torch.bincount(cells, minlength=self.counts.numel())
            self.reached |= self.counts > 0
            self._seen = n
        return {"cells_reached": float(self.reached.sum()), "cell_entropy": self.entropy()}

    def entropy(self) -> float:
        """The entropy (nats) of the stored goals' histogram over the cells (0 when none is stored)."""
        total = self.counts.sum()
        if not total:
            return 0.0
        p = self.counts[self.counts > 0].double() / total
        return max(0.0, float(-(p * p.log()).sum()))  # max: no -0.0 for one cell


def exploration_metrics(cfg: Any) -> Callable[[ReplayBuffer], dict[str, float]]:
    """The env-specific exploration scalars ``train.py`` logs with the others: :class:`CellsReached` for
    PointMaze (``env.id`` ``torchrl_mega/PointMaze-v0``), nothing for the other envs."""
    if cfg.env.id == POINTMAZE_ID:
        return CellsReached()
    return lambda replay: {}
