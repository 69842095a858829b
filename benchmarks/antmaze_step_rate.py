"""Raw step rate of the AntMaze goal envs: ``gymnasium.make``, uniform random actions, one thread.

Actions are drawn up front so the timing is the env's (the TimeLimit, order-enforcing and passive-checker
wrappers that ``gymnasium.make`` adds included); an episode that truncates after 500 steps is reset inside
the timed loop, as in a collector.

Example:
    PYTHONPATH=. python benchmarks/antmaze_step_rate.py --steps 20000
"""

from __future__ import annotations

import argparse
import os

# One thread for any BLAS NumPy uses (MuJoCo itself is single-threaded); set before NumPy loads.
for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import time  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import torchrl_mega  # noqa: E402, F401  (registers the ids)

ENV_IDS = ("torchrl_mega/AntMaze-v0", "torchrl_mega/AntMazeSmall-v0")


def step_rate(env_id: str, steps: int, seed: int = 0, repeats: int = 3) -> tuple[float, float]:
    """Median and best env steps per second of ``repeats`` timed runs of ``steps`` random-action steps.

    Args:
        env_id: a registered gymnasium id.
        steps: env steps per timed run.
        seed: seed of the env and of the actions.
        repeats: number of timed runs.

    Returns:
        (median steps/s, best steps/s).
    """
    env = gym.make(env_id)
    low, high = env.action_space.low, env.action_space.high
    actions = np.random.default_rng(seed).uniform(low, high, (steps, *low.shape)).astype(np.float32)
    rates = []
    for r in range(repeats):
        env.reset(seed=seed + r)
        start = time.perf_counter()
        for action in actions:
            _, _, terminated, truncated, _ = env.step(action)
            if terminated or truncated:
                env.reset()
        rates.append(steps / (time.perf_counter() - start))
    env.close()
    return float(np.median(rates)), float(np.max(rates))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000, help="env steps per timed run")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per env")
    args = parser.parse_args()
    print(f"{'env id':32s} {'steps':>8s} {'median steps/s':>15s} {'best steps/s':>13s}")
    for env_id in ENV_IDS:
        median, best = step_rate(env_id, args.steps, repeats=args.repeats)
        print(f"{env_id:32s} {args.steps:8d} {median:15.0f} {best:13.0f}")


if __name__ == "__main__":
    main()
