"""Test success: the greedy policy on the env's own desired goals."""

from __future__ import annotations

import math

import torch
from tensordict.nn import TensorDictModule
from torchrl.envs import EnvBase
from torchrl.envs.utils import ExplorationType, set_exploration_type

from torchrl_mega.envs.goal_env import SUCCESS_KEY


@torch.no_grad()
def evaluate(
    env: EnvBase,
    policy: TensorDictModule,
    episodes: int,
    max_steps: int,
    *,
    success: str = "final",
) -> dict[str, float]:
    """Runs ``episodes`` greedy episodes on a (batched) env and returns their success rate.

    Args:
        env: the evaluation env, with no goal-selection transform (the policy sees the desired goal).
        policy: the deterministic actor.
        episodes: number of episodes (rounded up to a multiple of the env's batch size).
        max_steps: episode length.
        success: ``"final"``: success of the last step (Fetch tasks, as in the paper); ``"any"``: success at
            any step (the mazes; episodes run their full length either way, as the reference's).

    Returns:
        ``{"test_success": ..., "test_episodes": ...}``.
    """
    n_envs = max(1, env.batch_size.numel())
    rounds = math.ceil(episodes / n_envs)
    results = []
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        for _ in range(rounds):
            td = env.rollout(max_steps, policy, break_when_any_done=False, auto_reset=True)
            flags = td.get(("next", SUCCESS_KEY)).reshape(n_envs, td.shape[-1]) > 0.5
            results.append(flags[:, -1] if success == "final" else flags.any(-1))
    flags = torch.cat(results)[:episodes].float()
    return {"test_success": float(flags.mean()), "test_episodes": float(flags.numel())}
