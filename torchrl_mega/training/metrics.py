"""Run-level exploration metrics computed from the replay buffer at log time."""

from __future__ import annotations

import torch
from torchrl.data import ReplayBuffer

from torchrl_mega.selection.candidates import NEXT_ACHIEVED_KEY, sample_stored, stored


@torch.no_grad()
def desired_goal_coverage(
    replay: ReplayBuffer,
    reward_fn,
    *,
    num_desired: int = 100,
    num_achieved: int = 10_000,
    env_goal_key: str = "env_goal",
    success_reward: float = 0.0,
) -> float:
    """Fraction of the desired-goal distribution covered by achieved goals.

    ``num_desired`` past desired goals of the environment are drawn from the buffer; one counts as covered
    when at least one of ``num_achieved`` stored achieved goals would have achieved it under the env's own
    reward (so "covered" means "within the success region"). An estimate of how much of the region the
    agent has visited, whatever it pursues.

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
    desired = sample_stored(replay, num_desired, env_goal_key)
    achieved = stored(replay, NEXT_ACHIEVED_KEY)
    if achieved.shape[0] > num_achieved:
        achieved = sample_stored(replay, num_achieved, NEXT_ACHIEVED_KEY)
    n, m = desired.shape[0], achieved.shape[0]
    pairs_g = desired[:, None].expand(n, m, desired.shape[-1]).reshape(n * m, -1)
    pairs_a = achieved[None].expand(n, m, achieved.shape[-1]).reshape(n * m, -1)
    success = reward_fn(pairs_a, pairs_g).reshape(n, m) >= success_reward
    return float(success.any(-1).float().mean())
