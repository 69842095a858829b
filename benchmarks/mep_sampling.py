"""MEP's replay under rfaab relabeling: sampling and refit time, today's MEPSampler against an older one.

    python benchmarks/mep_sampling.py [--size 200000] [--envs 2] [--samples 25] [--rounds 40] \
        [--before OLD_CHECKOUT]

Fills ``--size`` transitions (50-step episodes, goal 3-D), fits MEP's mixture once, then times steady-state
rounds as train.py runs them: ``--envs`` finished episodes written, then ``--samples`` batches of 256 sampled
(with rfaab_1_4_3_1_1 relabeling); finally one refit. Today's MEPSampler is a TorchRL ``PrioritizedSampler``
under ``RFAABSampler(..., sampler=MEPSampler(T))``. With ``--before``, the MEPSampler of that checkout's
``torchrl_mega/replay/mep.py`` (the multinomial-over-trajectories sampler with its ``relabel=`` hook, before
relabeling composed) is timed in the same run, alternating, each twice.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import time
from pathlib import Path

import torch
from tensordict import TensorDict
from threadpoolctl import threadpool_limits
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer

from torchrl_mega.replay import MEPSampler, RFAABSampler, RFAABWriter

T, GOAL = 50, 3


def reward_fn(ag: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
    return -((ag - g).norm(dim=-1, keepdim=True) > 0.05).float()


def episodes(n: int, seed: int) -> TensorDict:
    gen = torch.Generator().manual_seed(seed)
    ag = torch.randn(n, T + 1, GOAL, generator=gen).mul(0.05).cumsum(1)
    done = torch.zeros(n, T, 1, dtype=torch.bool)
    done[:, -1] = True
    goal = torch.randn(n, 1, GOAL, generator=gen).expand(n, T, GOAL).clone()
    obs = torch.randn(n, T + 1, 10, generator=gen)
    return TensorDict(
        {
            "observation": obs[:, :-1],
            "achieved_goal": ag[:, :-1],
            "desired_goal": goal,
            "action": torch.randn(n, T, 4, generator=gen),
            "next": {"observation": obs[:, 1:], "achieved_goal": ag[:, 1:], "desired_goal": goal},
        },
        [n, T],
    ).update({("next", "done"): done, ("next", "reward"): torch.zeros(n, T, 1)})


def old_mep_class(checkout: Path) -> type:
    spec = importlib.util.spec_from_file_location(
        "mep_before", checkout / "torchrl_mega" / "replay" / "mep.py"
    )
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.MEPSampler


def build(
    kind: str, size: int, fit_every: int, old_cls: type | None
) -> tuple[TensorDictReplayBuffer, object]:
    relabeler = RFAABSampler("rfaab_1_4_3_1_1", reward_fn)
    if kind == "before":
        mep = old_cls(T, fit_every=fit_every, relabel=relabeler.relabel)
        sampler = mep
    else:
        mep = MEPSampler(T, fit_every=fit_every)
        sampler = RFAABSampler("rfaab_1_4_3_1_1", reward_fn, sampler=mep)
    rb = TensorDictReplayBuffer(
        storage=LazyTensorStorage(size), writer=RFAABWriter(), sampler=sampler, batch_size=256
    )
    return rb, mep


def run(kind: str, args: argparse.Namespace, old_cls: type | None) -> tuple[float, float, float]:
    torch.manual_seed(0)
    rb, mep = build(kind, args.size + 10 * T * args.envs * args.rounds, args.size, old_cls)
    fill = episodes(args.size // T, 0)
    for i in range(0, fill.shape[0], 1000):  # as a collector's [envs, time] batches
        rb.extend(fill[i : i + 1000].reshape(args.envs, -1))
    start = time.perf_counter()
    rb.sample()  # the first fit
    fit = time.perf_counter() - start
    rounds = []
    for r in range(args.rounds):
        batch = episodes(args.envs, 1 + r)
        start = time.perf_counter()
        rb.extend(batch)
        for _ in range(args.samples):
            rb.sample()
        rounds.append(time.perf_counter() - start)
    mep.env_steps += args.size  # cross the next fit period: a refit at the next sample
    start = time.perf_counter()
    rb.sample()
    refit = time.perf_counter() - start
    assert mep.fits == 2, mep.fits
    return fit, statistics.median(rounds) * 1e3 / args.samples, refit


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--size", type=int, default=200_000)
    parser.add_argument("--envs", type=int, default=2, help="finished episodes written per round")
    parser.add_argument("--samples", type=int, default=25, help="batches sampled per round")
    parser.add_argument("--rounds", type=int, default=40)
    parser.add_argument("--before", type=Path, default=None, help="an older checkout to compare with")
    args = parser.parse_args()
    torch.set_num_threads(1)
    old_cls = old_mep_class(args.before) if args.before else None
    kinds = ("before", "now", "before", "now") if old_cls else ("now", "now")
    print(f"{args.size} transitions, {args.envs} episodes + {args.samples} samples of 256 per round")
    print("| sampler | first fit + sample (s) | ms per sample in steady state | refit + sample (s) |")
    print("|---|---|---|---|")
    for kind in kinds:
        fit, per_sample, refit = run(kind, args, old_cls)
        print(f"| {kind} | {fit:.2f} | {per_sample:.2f} | {refit:.2f} |", flush=True)


if __name__ == "__main__":
    with threadpool_limits(1):
        main()
