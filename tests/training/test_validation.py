"""Every numeric setting is checked at start: one line naming the value and its range."""

import pytest
from hydra import compose, initialize_config_dir

from tests.training.conftest import CONF
from torchrl_mega.training import ConfigError, validate_config


def _compose(*overrides):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose("config", overrides=["env=pointmaze", *overrides])


@pytest.mark.parametrize(
    "override,message",
    [
        ("train.batch_size=0", "train.batch_size=0: must be an integer >= 1"),
        ("train.batch_size=abc", "train.batch_size='abc': must be an integer >= 1"),
        ("train.batch_size=2.5", "train.batch_size=2.5: must be an integer >= 1"),
        ("train.num_envs=0", "train.num_envs=0: must be an integer >= 1"),
        ("train.total_steps=0", "train.total_steps=0: must be an integer >= 1"),
        ("train.total_steps=-1", "train.total_steps=-1: must be an integer >= 1"),
        ("train.total_steps=150", "train.total_steps=150 is less than one episode per training env"),
        ("train.buffer_size=100", "train.buffer_size=100: less than one episode per training env (200)"),
        ("train.eval_every=-5", "train.eval_every=-5: must be an integer >= 0"),
        ("seed=-1", "seed=-1: must be an integer in [0, 2^32)"),
        ("torch_threads=0", "torch_threads=0: must be an integer >= 1 or null"),
        ("agent.lr=0", "agent.lr=0: must be a number > 0"),
        ("agent.lr=nan", "agent.lr=nan: must be a number > 0"),
        ("agent.gamma=1", "agent.gamma=1: must be a number in [0, 1)"),
        ("agent.epsilon=2", "agent.epsilon=2: must be a number in [0, 1]"),
        ("agent.grad_clip=-1", "agent.grad_clip=-1: must be a number > 0 or null"),
        ("agent.hidden=[16,0]", "agent.hidden=[16, 0]: must be a list of layer widths >= 1"),
        ("agent.hidden=16", "agent.hidden=16: must be a list of layer widths >= 1"),
        ("train.progress=maybe", "train.progress='maybe': must be true or false"),
        ("train.objective=auc", "train.objective='auc': choose one of test_success, best_"),
    ],
)
def test_bad_values_are_one_line_errors(override, message):
    with pytest.raises(ConfigError) as err:
        validate_config(_compose(override))
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_good_values_pass_and_integral_floats_become_integers():
    cfg = _compose("train.total_steps=1e5", "agent.grad_clip=null", "torch_threads=null", "agent=td3")
    validate_config(cfg)
    assert cfg.train.total_steps == 100_000 and isinstance(cfg.train.total_steps, int)
    # exactly one episode per env is enough
    validate_config(_compose("train.num_envs=4", "train.total_steps=200", "train.buffer_size=200"))
