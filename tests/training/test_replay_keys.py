"""The training replay stores train.replay_keys (plus the writer's bookkeeping), and everything when null."""

import pytest
from hydra import compose, initialize_config_dir

from torchrl_mega.training import ConfigError, make_train_env

from .conftest import CONF, build

BOOKKEEPING = {"episode", "episode_step", "episode_steps_left"}


def stored_keys(overrides):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("config", overrides=["env=pointmaze", "selector=mega", "train.num_envs=2", *overrides])
    reward_fn, _, _, replay, selector = build(cfg)
    train_env = make_train_env(cfg, selector, reward_fn)
    train_env.set_seed(0)
    replay.extend(train_env.rollout(int(cfg.env.max_episode_steps), break_when_any_done=False))
    assert len(replay) == 2 * int(cfg.env.max_episode_steps)
    sample = replay.sample(8)  # relabeling finds everything it reads
    assert sample["desired_goal"].shape == (8, 2)
    return {k if isinstance(k, str) else ".".join(k) for k in replay[:].keys(True, True)}, cfg


def test_default_stores_the_configured_keys_only():
    keys, cfg = stored_keys([])
    assert keys == set(cfg.train.replay_keys) | BOOKKEEPING


def test_null_stores_everything_the_env_hands_over():
    keys, cfg = stored_keys(["train.replay_keys=null"])
    default = {
        "observation",
        "desired_goal",
        "achieved_goal",
        "env_goal",
        "action",
        "next.observation",
        "next.desired_goal",
        "next.achieved_goal",
        "next.reward",
        "next.done",
        "next.terminated",
    }
    assert cfg.train.replay_keys is None
    assert default | BOOKKEEPING | {"next.goal_reached_count", "next.is_success"} <= keys


def test_a_misspelt_key_is_a_one_line_config_error():
    with pytest.raises(ConfigError, match=r"train.replay_keys: \['next.obsrvation'\].*fix the names"):
        stored_keys(["train.replay_keys=[observation,next.obsrvation]"])
