"""Raw step rate of the Fetch goal envs, single process and single thread.

Each env is made with ``gymnasium.make`` (so the time limit and order-enforcing wrappers are included),
driven with uniform random actions drawn up front, and reset whenever an episode is truncated. The
reported rate is env steps per second, resets included, median over the rounds. The
gymnasium-robotics ids are the reference the paper's tasks are built on.

Usage:
    python benchmarks/fetch_step_rate.py [--steps 5000] [--repeats 3] [--json out.json]

The envs run interleaved (one timed pass of each per round) so that load from other processes
spreads over all of them.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Sequence

import gymnasium as gym
import gymnasium_robotics
import mujoco
import numpy as np
import torch

import torchrl_mega.envs  # noqa: F401  (registers the torchrl_mega ids)

OURS = (
    "torchrl_mega/FetchPickAndPlaceHard-v0",
    "torchrl_mega/FetchPickAndPlaceHeight-v0",
    "torchrl_mega/FetchStack2-v0",
)
REFERENCE = ("FetchReach-v4", "FetchPush-v4", "FetchPickAndPlace-v4")


class _Runner:
    """One env and its fixed random action sequence; ``run`` times one pass over the actions."""

    def __init__(self, env_id: str, steps: int, seed: int) -> None:
        self.env = gym.make(env_id)
        space = self.env.action_space
        rng = np.random.default_rng(seed)
        self.actions = rng.uniform(-1.0, 1.0, (steps, *space.shape)).astype(space.dtype)
        self.seed = seed
        self.env.reset(seed=seed)
        for a in self.actions[:100]:  # warm-up: the first steps touch fresh memory
            self.env.step(a)

    def run(self) -> float:
        env = self.env
        env.reset(seed=self.seed)
        start = time.perf_counter()
        for a in self.actions:
            _, _, terminated, truncated, _ = env.step(a)
            if terminated or truncated:
                env.reset()
        return len(self.actions) / (time.perf_counter() - start)


def _summary(rates: list[float]) -> dict[str, float]:
    median = float(np.median(rates))
    return {
        "steps_per_s": median,
        "ms_per_step": 1000.0 / median,
        "min_steps_per_s": float(min(rates)),
        "max_steps_per_s": float(max(rates)),
    }


def measure_all(
    env_ids: Sequence[str], steps: int = 5000, repeats: int = 3, seed: int = 0
) -> dict[str, dict[str, float]]:
    """Time ``steps`` random-action steps of each env, ``repeats`` rounds, envs interleaved.

    Interleaving the envs within each round spreads any load from other processes over all of them
    rather than over whichever env happened to run at the time.

    Args:
        env_ids: registered gymnasium ids.
        steps: env steps per timed run (resets on truncation are included in the time).
        repeats: number of rounds; the median rate is reported.
        seed: seeds the envs and the action sequences.

    Returns:
        Per id: ``steps_per_s`` (median), ``ms_per_step`` (its inverse), ``min_steps_per_s``,
        ``max_steps_per_s``.

    Example:
        >>> r = measure_all(["torchrl_mega/FetchStack2-v0"], steps=200, repeats=1)
        >>> r["torchrl_mega/FetchStack2-v0"]["steps_per_s"] > 0
        True
    """
    runners = {env_id: _Runner(env_id, steps, seed) for env_id in env_ids}
    rates: dict[str, list[float]] = {env_id: [] for env_id in env_ids}
    for _ in range(repeats):
        for env_id, runner in runners.items():
            rates[env_id].append(runner.run())
    for runner in runners.values():
        runner.env.close()
    return {env_id: _summary(r) for env_id, r in rates.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--json", type=str, default=None, help="also write the results here")
    args = parser.parse_args()

    torch.set_num_threads(1)
    gym.register_envs(gymnasium_robotics)
    print(
        f"python {platform.python_version()}, mujoco {mujoco.__version__}, gymnasium {gym.__version__}, "
        f"gymnasium-robotics {gymnasium_robotics.__version__}; {args.steps} steps x {args.repeats} repeats, "
        "1 thread, random actions, resets included"
    )
    results = measure_all(OURS + REFERENCE, steps=args.steps, repeats=args.repeats)
    print(f"{'env':45s} {'steps/s':>9s} {'ms/step':>8s} {'min':>8s} {'max':>8s}")
    for env_id, r in results.items():
        print(
            f"{env_id:45s} {r['steps_per_s']:9.0f} {r['ms_per_step']:8.3f} "
            f"{r['min_steps_per_s']:8.0f} {r['max_steps_per_s']:8.0f}"
        )
    if args.json:
        with open(args.json, "w") as f:
            json.dump(results, f, indent=2)


if __name__ == "__main__":
    main()
