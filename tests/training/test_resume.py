"""What ``resume=`` restores and what a resuming command may change; finished runs say so."""

import signal

import pytest
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from tests.training.conftest import CONF, build
from tests.training.test_logs import _train_script
from torchrl_mega.training import (
    RESUMABLE,
    ConfigError,
    RunFinished,
    RunGuard,
    RunProgress,
    RunStopped,
    apply_resume_changes,
    save_checkpoint,
    setup_run,
)

RUN = ["env=pointmaze", "selector=mega", "agent.hidden=[16,16]", "train.total_steps=1000", "seed=3"]


def _make_run(tmp_path, env_steps):
    """A run directory made by ``python train.py <RUN>`` with a checkpoint at ``env_steps`` of 1000."""
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg, _, _ = setup_run(compose("config", overrides=RUN), tmp_path / "first", RUN)
    progress = RunProgress.every(cfg.train.eval_every, cfg.train.log_every, cfg.train.checkpoint_every)
    progress.env_steps = env_steps
    progress.record_test(0.75)
    config = OmegaConf.to_container(cfg, resolve=True)
    save_checkpoint(tmp_path / "run", {"config": config, "progress": progress.state_dict()})
    return tmp_path / "run"


@pytest.fixture
def run_dir(tmp_path):
    return _make_run(tmp_path, 400)


def _resume(run_dir, *overrides):
    """``python train.py resume=<run_dir> <overrides>``'s setup: its config, run directory and checkpoint."""
    args = [f"resume={run_dir}", *overrides]
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return setup_run(compose("config", overrides=args), run_dir.parent / "hydra_out", args)


def test_resume_restores_the_run_config(run_dir):
    cfg, resumed_dir, checkpoint = _resume(run_dir)
    assert resumed_dir == run_dir.resolve() and checkpoint is not None
    assert (cfg.env.name, cfg.selector.name, list(cfg.agent.hidden), cfg.seed) == (
        "pointmaze",
        "mega",
        [16, 16],
        3,
    )


def test_resumable_overrides_apply(run_dir):
    args = ["++train.total_steps=5000", "agent.lr=1e-4", "train.eval_every=300", "torch_threads=1"]
    cfg, _, _ = _resume(run_dir, *args)
    assert (cfg.train.total_steps, cfg.agent.lr, cfg.train.eval_every) == (5000, 1e-4, 300)
    assert cfg.train.buffer_size == 5000 + 50 * 4  # a buffer that held the whole run grows with the budget
    cfg, _, _ = _resume(
        run_dir, "agent.compile=true", "agent.fused_adam=false"
    )  # kernels, not what is learned
    assert cfg.agent.compile and not cfg.agent.fused_adam


def test_a_checkpoint_from_before_the_kernel_settings_resumes_with_their_defaults(tmp_path):
    run_dir = _make_run(tmp_path, 400)
    from torchrl_mega.training.checkpoint import load_checkpoint

    state = load_checkpoint(run_dir / "checkpoint")
    for key in ("fused_adam", "compile", "compile_mode"):
        del state["config"]["agent"][key]
    save_checkpoint(run_dir, state)
    cfg, _, _ = _resume(run_dir)
    assert cfg.agent.fused_adam and not cfg.agent.compile and cfg.agent.compile_mode is None


def test_other_overrides_are_refused_listing_each_difference(run_dir):
    with pytest.raises(ConfigError) as err:
        _resume(run_dir, "agent.hidden=[32,32]", "seed=0", "train.total_steps=2000")
    message = str(err.value)
    assert message.startswith(
        f"resume={run_dir.resolve()}: agent.hidden=[32, 32] (the run has [16, 16]), seed=0 (the run has 3): "
        "cannot change when resuming; only train.total_steps, "
    )
    assert "\n" not in message and all(key in message for key in RESUMABLE)
    with pytest.raises(ConfigError, match=r"env.name='fetch_reach' \(the run has 'pointmaze'\)"):
        _resume(run_dir, "env=fetch_reach")
    with pytest.raises(ConfigError, match=r"agent.name='td3' \(the run has 'ddpg'\)"):
        _resume(run_dir, "agent=td3")


def test_the_original_command_may_be_repeated(run_dir):
    cfg, _, _ = _resume(run_dir, *RUN, "ablation=none", "hydra.run.dir=elsewhere")
    assert cfg.train.total_steps == 1000
    with pytest.raises(ConfigError, match=r"selector.cutoff=False \(the run has True\)"):
        _resume(run_dir, *RUN, "ablation=no_cutoff")  # a preset that changes something


def test_requeued_job_continues_its_run(run_dir, monkeypatch):
    # a requeued SLURM job runs its original command (no resume=) in its own directory again
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        with pytest.raises(ConfigError, match="holds the checkpoint of an earlier run"):
            setup_run(compose("config", overrides=RUN), run_dir, RUN)
        monkeypatch.setenv("SLURM_RESTART_COUNT", "1")
        cfg, resumed_dir, checkpoint = setup_run(compose("config", overrides=RUN), run_dir, RUN)
    assert (
        checkpoint is not None and resumed_dir == run_dir.resolve() and cfg.resume == str(run_dir.resolve())
    )


def test_finished_run_says_so_and_how_to_extend_it(tmp_path):
    run_dir = _make_run(tmp_path, 1000)
    with pytest.raises(RunFinished) as finished:
        _resume(run_dir)
    assert str(finished.value) == (
        f"{run_dir.resolve()} is finished: 1000 env steps (train.total_steps=1000), test success 0.75 "
        f"(best 0.75); to train it longer: python train.py resume={run_dir.resolve()} "
        "train.total_steps=<more than 1000>"
    )
    assert finished.value.summary["test_success"] == 0.75
    cfg, _, checkpoint = _resume(run_dir, "train.total_steps=2000")  # extended: it goes on
    assert cfg.train.total_steps == 2000 and checkpoint is not None


def test_budget_below_the_steps_made_is_refused(run_dir):
    with pytest.raises(ConfigError, match="train.total_steps=300, but the run is at env step 400 already"):
        _resume(run_dir, "train.total_steps=300")


def test_new_learning_rate_and_cadences_reach_the_restored_state():
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg = compose("config", overrides=["env=pointmaze", "agent.hidden=[16]", "train.eval_envs=2"])
    agent = build(cfg)[2]
    progress = RunProgress.every(5000, 1000, 100_000)
    progress.env_steps = 12_000
    progress.eval_cadence.due(12_000)  # next at 15000
    cfg.agent.lr, cfg.train.log_every, cfg.train.checkpoint_every = 1e-5, 300, 0
    apply_resume_changes(cfg, agent=agent, progress=progress)
    lrs = [g["lr"] for o in (agent.actor_optim, agent.critic_optim) for g in o.param_groups]
    assert lrs == [1e-5, 1e-5]
    assert progress.eval_cadence.next_at == 15_000  # unchanged period: its phase stays
    assert (progress.log_cadence.every, progress.log_cadence.next_at) == (300, 12_300)
    assert not progress.checkpoint_cadence.due(10**9)


# -- a run stopped and resumed grows its buffer as one that never stopped (issue 27.17) ------------------
# 4 envs of 50-step episodes: the first ones end at env step 200, where the agent's updates start
UNSTOPPED = [
    "env=pointmaze",
    "agent.hidden=[16,16]",
    "train.total_steps=600",
    "train.random_steps=100",
    "train.min_buffer=200",
    "train.batch_size=32",
    "train.eval_every=0",
    "train.log_every=100",
    "train.checkpoint_every=0",
    "train.progress=false",
    "torch_threads=1",
    "seed=5",
]


class StopAfter(RunGuard):
    """A guard (not entered) whose stop request comes after ``batches`` collector batches, as a SIGTERM's."""

    def __init__(self, run_dir, batches):
        super().__init__(run_dir)
        self.batches = batches

    @property
    def stop_requested(self):
        self.batches -= 1
        if self.batches <= 0:
            self.signum = signal.SIGTERM
        return self.signum is not None


def _train(overrides, run_dir, guard=None):
    """``python train.py <overrides>`` in this process: its run directory."""
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        cfg, run_dir, resume_from = setup_run(compose("config", overrides=overrides), run_dir, overrides)
    _train_script().train(cfg, run_dir, resume_from, guard)
    return run_dir


def _logged(run_dir):
    scalars = run_dir / "logs" / "scalars"
    return {name: (scalars / f"{name}.csv").read_text() for name in ("buffer_size", "optim_steps")}


@pytest.fixture(scope="module")
def unstopped(tmp_path_factory):
    return _logged(_train(UNSTOPPED, tmp_path_factory.mktemp("unstopped") / "run"))


@pytest.mark.parametrize("stops", [[33], [33, 7]], ids=["at 132", "at 132 and 160"])
def test_a_run_stopped_before_its_first_episodes_end_resumes_as_if_never_stopped(tmp_path, unstopped, stops):
    # a stop at env step 132 lost the unfinished episodes' 132 transitions (an empty buffer saved nothing),
    # and the restarted envs ended their episodes 132 steps later than the run that never stopped: the
    # buffer stayed 200 short at every log row, updates started 132 env steps late. At 160 the envs are
    # inside the first episodes after the first resume.
    run_dir = tmp_path / "run"
    for i, batches in enumerate(stops):
        args = UNSTOPPED if i == 0 else [f"resume={run_dir}"]
        with pytest.raises(RunStopped):
            _train(args, run_dir if i == 0 else tmp_path / "hydra_out", StopAfter(run_dir, batches))
    _train([f"resume={run_dir}"], tmp_path / "hydra_out")
    assert _logged(run_dir) == unstopped  # buffer size and optimisation steps at every log row
