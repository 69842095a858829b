"""Time one optimisation step of the base agent (DDPG / TD3) at a given size.

    python benchmarks/optimisation_step.py [--hidden 512 512 512] [--batch 2000] [--threads 2] [--device cpu]

Uses FetchStack2-like sizes (obs 40, goal 6, action 4) and the library's own agent; prints the median.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from tensordict import TensorDict

from torchrl_mega.agent import GoalConditionedAgent, GoalDDPGLoss, GoalTD3Loss, make_actor_critic


def batch(n: int, obs: int, goal: int, act: int, device: str) -> TensorDict:
    def nxt():
        return {
            "observation": torch.randn(n, obs),
            "desired_goal": torch.randn(n, goal),
            "reward": -torch.ones(n, 1),
            "done": torch.zeros(n, 1, dtype=torch.bool),
            "terminated": torch.zeros(n, 1, dtype=torch.bool),
        }

    td = TensorDict(
        {
            "observation": torch.randn(n, obs),
            "desired_goal": torch.randn(n, goal),
            "action": torch.rand(n, act),
        },
        [n],
    )
    td["next"] = TensorDict(nxt(), [n])
    return td.to(device)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--hidden", type=int, nargs="+", default=[512, 512, 512])
    p.add_argument("--batch", type=int, default=2000)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--repeats", type=int, default=20)
    p.add_argument("--device", default="cpu")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    data = batch(args.batch, 40, 6, 4, args.device)
    for name, cls, kwargs in (("ddpg", GoalDDPGLoss, {}), ("td3", GoalTD3Loss, {"policy_delay": 2})):
        actor, critic, norm = make_actor_critic(40, 6, 4, 1.0, hidden=tuple(args.hidden))
        actor, critic = actor.to(args.device), critic.to(args.device)
        agent = GoalConditionedAgent(actor, critic, norm, cls(actor, critic), **kwargs).to(args.device)
        for _ in range(3):
            agent.update(data)
        times = []
        for _ in range(args.repeats):
            if args.device.startswith("cuda"):
                torch.cuda.synchronize()
            t0 = time.perf_counter()
            agent.update(data)
            if args.device.startswith("cuda"):
                torch.cuda.synchronize()
            times.append(time.perf_counter() - t0)
        ms = statistics.median(times) * 1e3
        setting = f"hidden {args.hidden}, batch {args.batch}, {args.threads} threads, {args.device}"
        print(f"{name}: {setting}: {ms:.1f} ms/step")


if __name__ == "__main__":
    main()
