"""Step rate of the batched PointMaze core and of the single gymnasium env, on one CPU core.

Prints a table of N (mazes stepped together) and single-maze steps per second for
``PointMazeDynamics.step``, then the single-point ``step_xy`` rate and the rate of
``gymnasium.make("torchrl_mega/PointMaze-v0")`` (TimeLimit + checker wrappers, resets included) and of
its unwrapped env. Random actions in [-1, 1]^2 (clipped to 0.95) are drawn beforehand; points start in
the start cell and random-walk, so they meet walls often.

Usage:
    python benchmarks/pointmaze_batched.py                 # N = 1, 10, 100, 1000, 10000, 100000
    python benchmarks/pointmaze_batched.py --sizes 1000 10000 --seconds 1.0

Example:
    >>> from benchmarks.pointmaze_batched import batched_rate
    >>> batched_rate(1000, seconds=0.05) > 0
    True
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

# Runnable from a source checkout without installing the package.
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import datetime  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import torchrl_mega  # noqa: E402, F401  (registers the ids)
from torchrl_mega.envs.pointmaze import PointMazeDynamics  # noqa: E402

ENV_ID = "torchrl_mega/PointMaze-v0"


def _timed(run_steps, steps_per_call: int, seconds: float, repeats: int) -> float:
    """Median single-maze steps/s over ``repeats`` runs of about ``seconds`` each."""
    run_steps(1)  # warm up
    t0 = time.perf_counter()
    run_steps(1)
    calls = max(1, int(seconds / max(time.perf_counter() - t0, 1e-9)))
    rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_steps(calls)
        rates.append(calls * steps_per_call / (time.perf_counter() - t0))
    return statistics.median(rates)


def batched_rate(n: int, seconds: float = 0.5, repeats: int = 3, seed: int = 0) -> float:
    """Single-maze steps per second of ``PointMazeDynamics.step`` on ``n`` mazes at once.

    Args:
        n: number of mazes stepped together.
        seconds: approximate length of one timed run.
        repeats: timed runs; the median is returned.
        seed: seed of positions and actions.
    """
    rng = np.random.default_rng(seed)
    dyn = PointMazeDynamics()
    actions = rng.uniform(-1.0, 1.0, size=(16, n, 2))
    state = {"pos": dyn.sample_start(rng, n), "i": 0}

    def run(k: int) -> None:
        pos, i = state["pos"], state["i"]
        for _ in range(k):
            pos = dyn.step(pos, actions[i & 15])
            i += 1
        state["pos"], state["i"] = pos, i

    return _timed(run, n, seconds, repeats)


def step_xy_rate(seconds: float = 0.5, repeats: int = 3, seed: int = 0) -> float:
    """Steps per second of the single-point ``PointMazeDynamics.step_xy`` (plain Python floats)."""
    rng = np.random.default_rng(seed)
    dyn = PointMazeDynamics()
    actions = rng.uniform(-1.0, 1.0, size=(1024, 2)).tolist()
    state = {"x": 0.0, "y": 0.0, "i": 0}

    def run(k: int) -> None:
        x, y, i = state["x"], state["y"], state["i"]
        for _ in range(k):
            dx, dy = actions[i & 1023]
            x, y = dyn.step_xy(x, y, dx, dy)
            i += 1
        state.update(x=x, y=y, i=i)

    return _timed(run, 1, seconds, repeats)


def env_rate(unwrapped: bool, seconds: float = 0.5, repeats: int = 3, seed: int = 0) -> float:
    """Steps per second of one env from ``gymnasium.make`` (or its unwrapped env), resets included."""
    env = gym.make(ENV_ID)
    if unwrapped:
        env = env.unwrapped
    env.reset(seed=seed)
    actions = list(np.random.default_rng(seed).uniform(-1.0, 1.0, size=(1024, 2)).astype(np.float32))
    state = {"i": 0, "t": 0}

    def run(k: int) -> None:
        i, t = state["i"], state["t"]
        for _ in range(k):
            _, _, terminated, truncated, _ = env.step(actions[i & 1023])
            i += 1
            t += 1
            if terminated or truncated or t == 50:
                env.reset()
                t = 0
        state.update(i=i, t=t)

    return _timed(run, 1, seconds, repeats)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 10, 100, 1000, 10000, 100000])
    parser.add_argument("--seconds", type=float, default=0.5, help="length of one timed run")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per entry (median reported)")
    parser.add_argument("--cpu", type=int, default=None, help="pin to this core (default: first allowed)")
    args = parser.parse_args()

    if hasattr(os, "sched_setaffinity"):
        allowed = sorted(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {args.cpu if args.cpu is not None else allowed[0]})
        pinned = sorted(os.sched_getaffinity(0))
    else:
        pinned = []
    now = datetime.datetime.now().isoformat(timespec="seconds")
    print(f"# {now}  {platform.processor() or platform.machine()}")
    print(
        f"# python {platform.python_version()}, numpy {np.__version__}, gymnasium {gym.__version__}; "
        f"cores visible {os.cpu_count()}, pinned to {pinned}; median of {args.repeats} x {args.seconds}s"
    )
    print(f"{'N':>8} | {'steps/s':>14} | {'us per batch step':>17}")
    print("-" * 46)
    for n in args.sizes:
        rate = batched_rate(n, args.seconds, args.repeats)
        print(f"{n:>8} | {rate:>14,.0f} | {n / rate * 1e6:>17.1f}")
    print()
    print(f"{'single point / env':<44} | {'steps/s':>10}")
    print("-" * 57)
    print(f"{'PointMazeDynamics.step_xy':<44} | {step_xy_rate(args.seconds, args.repeats):>10,.0f}")
    print(f"{'PointMazeEnv (unwrapped)':<44} | {env_rate(True, args.seconds, args.repeats):>10,.0f}")
    print(f"{'gymnasium.make(' + ENV_ID + ')':<44} | {env_rate(False, args.seconds, args.repeats):>10,.0f}")


if __name__ == "__main__":
    main()
