"""rfaab relabeling against TorchRL's HERReplayBuffer (future) on the same data.

    python benchmarks/relabel_vs_her.py [--size 1000000] [--batch 2000] [--threads 1]

Fills 1M transitions of FetchPush-like shapes (obs 25, goal 3, action 4; 50-step episodes) into
(a) a plain TensorDictReplayBuffer (uniform sampling, no relabeling: the floor),
(b) TorchRL's HERReplayBuffer with strategy "future" (her_ratio 0.8, i.e. future_4), and
(c) our RFAABWriter + RFAABSampler with rfaab_1_4_3_1_1 (all five groups) and with future_4,
then times ``sample(batch)`` (median of repeats, including reward recomputation) and prints a table.
"""

from __future__ import annotations

import argparse
import statistics
import time

import torch
from tensordict import TensorDict
from torchrl.data import HERReplayBuffer, LazyTensorStorage, TensorDictReplayBuffer

from torchrl_mega.replay import RFAABSampler, RFAABWriter

T, OBS, GOAL, ACT = 50, 25, 3, 4


def reward_from_goals(achieved: torch.Tensor, goal: torch.Tensor) -> torch.Tensor:
    return -((achieved - goal).norm(dim=-1, keepdim=True) > 0.05).float()


def episodes(n_episodes: int) -> TensorDict:
    shape = (n_episodes, T)
    ag = torch.randn(n_episodes, T + 1, GOAL)
    obs = torch.randn(n_episodes, T + 1, OBS)  # next observation at t is the observation at t + 1
    done = torch.zeros(*shape, 1, dtype=torch.bool)
    done[:, -1] = True
    goal = torch.randn(n_episodes, 1, GOAL).expand(*shape, GOAL).clone()
    return TensorDict(
        {
            "observation": obs[:, :-1],
            "achieved_goal": ag[:, :-1],
            "desired_goal": goal,
            "env_goal": goal.clone(),
            "action": torch.randn(*shape, ACT),
            "next": {
                "observation": obs[:, 1:],
                "achieved_goal": ag[:, 1:],
                "desired_goal": goal,
                "env_goal": goal.clone(),
                "reward": torch.zeros(*shape, 1),
                "done": done,
                "terminated": torch.zeros(*shape, 1, dtype=torch.bool),
            },
        },
        list(shape),
    )


def time_sample(rb, batch: int, repeats: int) -> float:
    for _ in range(5):
        rb.sample(batch)
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        rb.sample(batch)
        times.append(time.perf_counter() - t0)
    return statistics.median(times) * 1e3


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--size", type=int, default=1_000_000)
    parser.add_argument("--batch", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    data = episodes(args.size // T)
    flat = data.reshape(-1)

    def her_reward(td):
        return reward_from_goals(td["next", "achieved_goal"], td["desired_goal"])

    buffers = {}
    plain = TensorDictReplayBuffer(storage=LazyTensorStorage(args.size))
    plain.extend(flat)
    buffers["TensorDictReplayBuffer (uniform, no relabeling)"] = plain
    her = HERReplayBuffer(
        reward_fn=her_reward,
        her_ratio=0.8,
        strategy="future",
        achieved_goal_key=("next", "achieved_goal"),
        storage=LazyTensorStorage(args.size),
    )
    her.extend(flat)
    buffers["HERReplayBuffer future (her_ratio 0.8)"] = her
    for name in ("future_4", "rfaab_1_4_3_1_1"):
        rb = TensorDictReplayBuffer(
            storage=LazyTensorStorage(args.size),
            writer=RFAABWriter(),
            sampler=RFAABSampler(name, reward_from_goals),
        )
        rb.extend(data)
        buffers[f"RFAAB {name}"] = rb
    head = f"sample({args.batch}) from {args.size:,} transitions, {args.threads} thread(s)"
    print(f"{head}, median of {args.repeats}")
    print("| buffer | ms per sample |\n|---|---|")
    for name, rb in buffers.items():
        assert len(rb) == args.size, (name, len(rb))
        print(f"| {name} | {time_sample(rb, args.batch, args.repeats):.2f} |")


if __name__ == "__main__":
    main()
