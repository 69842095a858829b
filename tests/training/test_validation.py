"""Every setting is checked at start: a key no schema has, a wrong type or a value out of range is one line
naming it (the types when Hydra composes, and before, on the command line; the ranges at start)."""

import pytest
from hydra import compose, initialize_config_dir
from hydra.errors import ConfigCompositionException
from omegaconf import OmegaConf

from tests.training.conftest import CONF
from torchrl_mega.training import ConfigError, validate_config
from torchrl_mega.training.cli import check_overrides, normalize_overrides


def _compose(*overrides):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose("config", overrides=["env=pointmaze", *overrides])


@pytest.mark.parametrize(
    "override,message",
    [
        ("train.batch_size=0", "train.batch_size=0: must be an integer >= 1"),
        ("train.num_envs=0", "train.num_envs=0: must be an integer >= 1"),
        ("train.total_steps=0", "train.total_steps=0: must be an integer >= 1"),
        ("train.total_steps=-1", "train.total_steps=-1: must be an integer >= 1"),
        ("train.total_steps=150", "train.total_steps=150 is less than one episode per training env"),
        ("train.buffer_size=100", "train.buffer_size=100: less than one episode per training env (200)"),
        ("train.eval_every=-5", "train.eval_every=-5: must be an integer >= 0"),
        ("seed=-1", "seed=-1: must be an integer in [0, 2^32)"),
        ("torch_threads=0", "torch_threads=0: must be an integer >= 1 or null"),
        ("agent.lr=0", "agent.lr=0.0: must be a number > 0"),
        ("agent.lr=nan", "agent.lr=nan: must be a number > 0"),
        ("agent.gamma=1", "agent.gamma=1.0: must be a number in [0, 1)"),
        ("agent.epsilon=2", "agent.epsilon=2.0: must be a number in [0, 1]"),
        ("agent.grad_clip=-1", "agent.grad_clip=-1.0: must be a number > 0 or null"),
        ("agent.hidden=[16,0]", "agent.hidden=[16, 0]: must be a list of layer widths >= 1"),
        ("train.objective=auc", "train.objective='auc': choose one of test_success, best_"),
    ],
)
def test_bad_values_are_one_line_errors(override, message):
    with pytest.raises(ConfigError) as err:
        validate_config(_compose(override))
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


@pytest.mark.parametrize(
    "argv,message",
    [
        (["train.batch_size=abc"], "train.batch_size=abc: Value 'abc' of type 'str' could not be converted"),
        (["train.batch_size=2.5"], "train.batch_size=2.5: Value '2.5' of type 'float' could not be"),
        (["train.progress=maybe"], "train.progress=maybe: Value 'maybe' is not a valid bool"),
        (["agent.hidden=16"], "agent.hidden=16: Invalid value assigned: int is not a ListConfig"),
        (["selector=omega", "selector.bias=abc"], "selector.bias=abc: Value 'abc' of type 'str'"),
        (["+train.totl_steps=5"], "train.totl_steps: not a setting (did you mean train.total_steps?"),
        (["train.totl_steps=5"], "train.totl_steps: not a setting (did you mean train.total_steps?"),
        (["env.idd=x"], "env.idd: not a setting (did you mean env.id?"),
        (["selector.biass=1"], "selector.biass: not a setting of any selector (did you mean selector.bias?"),
        (["selector=env", "selector.bias=1"], "selector.bias: not a setting of selector=env (the settings"),
        (["selector=env,mega", "+selector.num_candidates=5"], "selector.num_candidates: not a setting of"),
        (["agent=ddpg", "agent.policy_noise=0.2"], "agent.policy_noise: not a setting of agent=ddpg"),
    ],
)
def test_command_line_keys_and_types_are_one_line_errors(argv, message):
    error = check_overrides(argv, CONF)
    assert error is not None and error.startswith(message), error
    assert "\n" not in error and "torchrl_mega/config.py" in error or "Value" in error or "Invalid" in error


@pytest.mark.parametrize(
    "argv",
    [
        ["selector=omega", "selector.bias=-2"],
        ["selector.bias=-2"],  # a preset may choose omega: left to Hydra, which knows
        ["agent=td3", "agent.policy_noise=0.2"],
        ["env=point_maze_umaze", "+env.kwargs.continuing_task=true"],  # free-form: the env's arguments
        ["search.real=1"],
        ["logger=wandb", "logger.wandb_kwargs.mode=offline"],
        ["-m", "seed=0,1", "selector=mega,omega", "selector.num_candidates=5"],
        ["train.buffer_size=null", "~train.mep", "hydra.launcher.n_jobs=2"],
    ],
)
def test_valid_settings_pass_the_command_line_check(argv):
    assert check_overrides(argv, CONF) is None


def test_a_key_added_past_the_command_line_is_refused_at_start():
    """Hydra's ``+key=`` adds a key even to a typed config (e.g. from a preset file): validate_config
    refuses it, with the setting it may have meant."""
    cfg = _compose("+train.totl_steps=5", "selector=mega")
    with pytest.raises(
        ConfigError, match=r"^train\.totl_steps: not a setting \(did you mean train\.total_steps"
    ):
        validate_config(cfg)
    cfg = _compose("selector=mega", "+selector.numcandidates=5")
    with pytest.raises(ConfigError, match=r"^selector\.numcandidates: not a setting \(did you mean"):
        validate_config(cfg)


def test_integral_floats_are_passed_on_as_integers():
    args = normalize_overrides(
        ["train.total_steps=1e5", "agent.lr=1e-3", "train.buffer_size=2e6", "seed=1,2"]
    )
    assert args == ["train.total_steps=100000", "agent.lr=1e-3", "train.buffer_size=2000000", "seed=1,2"]
    cfg = _compose(*args[:3], "agent.grad_clip=null", "torch_threads=null", "agent=td3")
    validate_config(cfg)
    assert cfg.train.total_steps == 100_000 and isinstance(cfg.train.total_steps, int)
    # exactly one episode per env is enough
    validate_config(_compose("train.num_envs=4", "train.total_steps=200", "train.buffer_size=200"))


def test_types_are_enforced_when_hydra_composes():
    with pytest.raises(ConfigCompositionException):
        _compose("train.batch_size=abc")
    assert OmegaConf.get_type(_compose().train.total_steps) is int


@pytest.mark.parametrize(
    "argv,message",
    [
        (["selector=mega", "selector.cutoff_window=0"], "selector.cutoff_window=0: must be an integer >= 1"),
        (["selector.cutoff_window=0"], "selector.cutoff_window=0: must be an integer >= 1"),
        (["density=flow", "density.num_transforms=0"], "density.num_transforms=0: must be an integer >= 1"),
        (
            ["selector=mega", "selector.num_candidates=0"],
            "selector.num_candidates=0: must be an integer >= 1",
        ),
        (["selector=omega", "selector.kl_samples=-1"], "selector.kl_samples=-1: must be an integer >= 1"),
        (["selector=mega", "density.bandwidth=0"], "density.bandwidth=0.0: must be a number > 0"),
        (["density=rnd", "density.lr=-1"], "density.lr=-1.0: must be a number > 0"),
        (["density=flow", "density.hidden_features=[0]"], "density.hidden_features=[0]: must be a list of"),
        (["selector=goaldisc", "selector.history=0"], "selector.history=0: must be an integer >= 1"),
        (["selector=mega", "selector.cutoff_raise_at=0.9"], "selector.cutoff_raise_at=0.9: must be below"),
        (["env=pointmaze", "env.eval_success=all"], "env.eval_success='all': choose one of final, any"),
        (["env.go_explore=-1"], "env.go_explore=-1.0: must be a number >= 0"),
        (["-m", "seed=0,1", "train.batch_size=32,0"], "train.batch_size=0: must be an integer >= 1"),
        (
            ["-m", "selector=mega,glob(om*)", "selector.num_candidates=0"],
            "selector.num_candidates=0: must be",
        ),
        (["+experiment=cpu_pointmaze", "train.total_steps=10"], "train.total_steps=10 is less than one"),
        (["agent.lr=0", "resume=/somewhere"], "agent.lr=0.0: must be a number > 0"),  # a resume's change
        (["device=tpu"], "device=tpu: not a torch device: use device=cpu or device=cuda"),
        (["env=pointmaze", "+env.kwargs.foo=1"], "env.kwargs.foo: not an option of the batched PointMaze"),
        (["env=pointmaze", "env.batched=false", "+env.kwargs.foo=1"], "env.kwargs.foo: not an argument of"),
        (["+env.kwargs.foo=1"], "env.kwargs.foo: FetchReach-v4 does not take it"),
    ],
)
def test_ranges_devices_and_env_arguments_are_checked_before_hydra(argv, message):
    error = check_overrides(argv, CONF)
    assert error is not None and error.startswith(message) and "\n" not in error, error


def test_valid_group_settings_and_env_arguments_pass_before_hydra():
    assert check_overrides(["env=point_maze_umaze", "+env.kwargs.continuing_task=true"], CONF) is None
    assert check_overrides(["-m", "selector=env,mega,omega", "density=kde,flow,rnd"], CONF) is None
    assert check_overrides(["selector=entropy_gain", "selector.bandwidth=null"], CONF) is None


@pytest.mark.parametrize(
    "arg,message",
    [
        ("selector.cutoff_window=0", "error: selector.cutoff_window=0: must be an integer >= 1"),
        ("device=tpu", "error: device=tpu: not a torch device: use device=cpu or device=cuda"),
    ],
)
def test_train_py_refuses_before_hydra_writes_the_run_directory(tmp_path, arg, message):
    from tests.training.test_train import run

    proc = run(
        ["env=pointmaze", "selector=mega", arg, f"hydra.run.dir={tmp_path}/run"], tmp_path, check=False
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert [line for line in proc.stderr.splitlines() if line.startswith("error:")] == [message]
    assert not (tmp_path / "run" / ".hydra").exists() and not (tmp_path / "run" / "train.log").exists()
