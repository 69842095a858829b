"""What storing only ``train.replay_keys`` saves: replay ``sample()`` time and bytes per transition.

    python benchmarks/replay_keys.py [--env pointmaze] [--size 400000] [--batch 256 2000] [--threads 1]

Builds train.py's own training env (goal-selection transform, go-explore) and replay buffer from the Hydra
config, collects random-action episodes from it, fills the buffer to ``--size`` transitions by writing those
episodes again, and times ``sample(batch)`` (rfaab_1_4_3_1_1 relabeling included; median of repeats) with
the default ``train.replay_keys`` and with ``train.replay_keys=null`` (every entry the env hands over).
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir

from torchrl_mega.training import (
    make_agent,
    make_eval_env,
    make_relabeler,
    make_replay,
    make_reward_fn,
    make_selector,
    make_train_env,
)

sys.path.insert(0, str(Path(__file__).resolve().parent))
from relabel_vs_her import time_sample  # noqa: E402  (median ms of sample(batch), after 5 warm-up calls)

CONF = str(Path(__file__).resolve().parents[1] / "conf")


def filled_replay(env_name: str, size: int, overrides: list[str]):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose(
            "config",
            overrides=[f"env={env_name}", "selector=mega", f"train.buffer_size={size}", *overrides],
        )
    reward_fn = make_reward_fn(cfg)
    env = make_eval_env(cfg)
    replay = make_replay(cfg, make_relabeler(cfg, reward_fn))
    selector = make_selector(cfg, replay=replay, agent=make_agent(cfg, env), reward_fn=reward_fn, env=env)
    train_env = make_train_env(cfg, selector, reward_fn)
    train_env.set_seed(0)
    episodes = train_env.rollout(int(cfg.env.max_episode_steps), break_when_any_done=False)
    while len(replay) + episodes.numel() <= size:
        replay.extend(episodes)
    return replay


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="pointmaze")
    parser.add_argument("--size", type=int, default=400_000)
    parser.add_argument("--batch", type=int, nargs="+", default=[256, 2000])
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    warnings.filterwarnings("ignore", message="Got conflicting batch_sizes")  # sample(batch) on purpose

    rows = []
    for label, overrides in (
        ("train.replay_keys (default)", []),
        ("null (everything)", ["train.replay_keys=null"]),
    ):
        replay = filled_replay(args.env, args.size, overrides)
        data = replay.storage._storage
        fields = list(data.keys(True, True))
        per_transition = sum(data.get(k)[0].numel() * data.get(k).element_size() for k in fields)
        times = [time_sample(replay, batch, args.repeats) for batch in args.batch]
        rows.append((label, len(fields), per_transition, times))
        del replay, data

    print(f"{args.env}: {args.size:,} stored transitions, median of {args.repeats}, {args.threads} thread(s)")
    header = " | ".join(f"ms per sample({b})" for b in args.batch)
    print(f"| replay stores | fields | bytes per transition | {header} |")
    print("|---|---|---|" + "---|" * len(args.batch))
    for label, n, size, times in rows:
        print(f"| {label} | {n} | {size} | " + " | ".join(f"{t:.3f}" for t in times) + " |")


if __name__ == "__main__":
    main()
