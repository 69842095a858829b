"""Shared set-up of the training tests: train.py's parts, built by its own factories."""

from pathlib import Path

from torchrl_mega.training import (
    make_agent,
    make_eval_env,
    make_relabeler,
    make_replay,
    make_reward_fn,
    make_selector,
)

CONF = str(Path(__file__).resolve().parents[2] / "conf")


def build(cfg):
    """``(reward_fn, eval env, agent, replay, selector)`` as train.py builds them."""
    reward_fn = make_reward_fn(cfg)
    env = make_eval_env(cfg)
    agent = make_agent(cfg, env)
    replay = make_replay(cfg, make_relabeler(cfg, reward_fn))
    selector = make_selector(cfg, replay=replay, agent=agent, reward_fn=reward_fn, env=env)
    return reward_fn, env, agent, replay, selector
