"""conf/experiment presets, ablations, searches and launchers: they compose to what they promise, and run."""

import importlib.util
import math
import re
from pathlib import Path

import pytest
import torch
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from tests.training.test_train import SHORT_EPISODES, run
from torchrl_mega.replay import RFAABRatios
from torchrl_mega.training import ConfigError, setup_run

ROOT = Path(__file__).resolve().parents[2]
CONF = ROOT / "conf"

# preset -> (env, selector, density) it composes to, and its sweep (key -> number of values) in a multirun
PRESETS = {
    "paper_pointmaze": ("pointmaze", "env", "kde", {"selector": 7, "seed": 5}),
    "paper_antmaze": ("antmaze", "env", "kde", {"selector": 7, "seed": 5}),
    "paper_fetch_pick_and_place_hard": (
        "fetch_pick_and_place_hard",
        "env",
        "kde",
        {"selector": 7, "seed": 5},
    ),
    "paper_fetch_stack2": ("fetch_stack2", "env", "kde", {"selector": 7, "seed": 5}),
    "paper_fetch_height": (
        "fetch_pick_and_place_height",
        "env",
        "kde",
        {"selector": 2, "env.kwargs.height_range": 3, "seed": 3},
    ),
    "paper_density_pointmaze": ("pointmaze", "mega", "kde", {"density": 3, "seed": 3}),
    "paper_ablation_pointmaze": ("pointmaze", "mega", "kde", {"ablation": 4, "seed": 3}),
    "paper_ablation_fetch_stack2": ("fetch_stack2", "mega", "kde", {"ablation": 4, "seed": 3}),
    "paper_entropy_gain_pointmaze": ("pointmaze", "env", "kde", {"selector": 4, "seed": 3}),
    "paper_antmaze_small": ("antmaze_small", "env", "kde", {"selector": 2, "seed": 3}),
    "cpu_pointmaze": ("pointmaze", "env", "kde", {}),
    "cpu_fetch_push": ("fetch_push", "env", "kde", {}),
    "cpu_pointmaze_long": ("pointmaze", "env", "kde", {}),
    "cpu_pointmaze_solve": ("pointmaze", "env", "kde", {}),
    "cpu_selectors_pointmaze": ("pointmaze", "env", "kde", {"selector": 5, "seed": 3}),
    "cpu_ablation_pointmaze": ("pointmaze", "mega", "kde", {"ablation": 4, "seed": 3}),
    "cpu_density_pointmaze": ("pointmaze", "mega", "kde", {"density": 3, "seed": 3}),
    "search_rfaab_pointmaze": ("pointmaze", "mega", "kde", None),
    "search_agent_pointmaze": ("pointmaze", "mega", "kde", None),
}


def _compose(overrides, hydra=False):
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose("config", overrides=overrides, return_hydra_config=hydra)


def _sweep_sizes(params) -> dict[str, int]:
    sizes = {}
    for key, value in (params or {}).items():
        value = str(value)
        if value.startswith("choice("):
            sizes[key] = len(value[len("choice(") : -1].split(","))
        else:  # a basic-sweeper list; bracketed values are single elements
            sizes[key] = len(re.findall(r"\[[^\]]*\]|[^,\[\]]+", value))
    return sizes


def test_every_preset_is_listed_here():
    assert sorted(p.stem for p in (CONF / "experiment").glob("*.yaml")) == sorted(PRESETS)


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_preset_composes(preset):
    env, selector, density, sweep = PRESETS[preset]
    cfg = _compose([f"+experiment={preset}"], hydra=True)
    assert (cfg.env.name, cfg.selector.name, cfg.density.name) == (env, selector, density)
    RFAABRatios.parse(cfg.relabel)  # resolves, and is a valid strategy
    params = cfg.hydra.sweeper.params
    if sweep is not None:
        assert _sweep_sizes(params) == sweep
    if preset.startswith("paper_"):  # the paper's agent and budget
        assert list(cfg.agent.hidden) == [512, 512, 512] and cfg.train.batch_size == 2000
        assert cfg.train.total_steps >= 1_000_000
    if preset == "cpu_pointmaze_solve":  # the headline study: a larger learning budget, 1M steps
        assert list(cfg.agent.hidden) == [256, 256] and cfg.train.batch_size == 512
        assert (cfg.train.optimize_every, cfg.train.total_steps, cfg.env.name) == (2, 1_000_000, "pointmaze")
    elif preset.startswith("cpu_") and preset != "cpu_fetch_push":
        assert list(cfg.agent.hidden) == [128, 128] and cfg.train.batch_size == 256
        assert cfg.train.total_steps == (400_000 if preset.endswith("_long") else 150_000)


def test_paper_presets_carry_the_papers_settings():
    stack2 = _compose(["+experiment=paper_fetch_stack2"])
    stack2_settings = (stack2.train.optimize_every, stack2.relabel, stack2.train.total_steps)
    assert stack2_settings == (10, "rfaab_1_5_2_1_1", 10**7)
    ablation = _compose(["+experiment=paper_ablation_fetch_stack2"])
    assert (ablation.agent.action_l2, ablation.agent.target_update_every, ablation.agent.grad_clip) == (
        0.01,
        10,
        None,
    )
    push = _compose(["+experiment=cpu_fetch_push"])
    assert (push.relabel, push.agent.action_noise, push.agent.epsilon, list(push.agent.hidden)) == (
        "future_4",
        0.2,
        0.3,
        [256, 256, 256],
    )
    antmaze = _compose(["+experiment=paper_antmaze"])
    assert (antmaze.agent.gamma, antmaze.train.optimize_every, antmaze.env.go_explore) == (0.99, 2, 0.01)
    small = _compose(["+experiment=paper_antmaze_small"])
    assert small.env.kwargs.goal_distribution == "coverage"
    pointmaze = _compose(["+experiment=paper_pointmaze", "selector=mega"])
    assert (pointmaze.train.total_steps, pointmaze.train.optimize_every, pointmaze.relabel) == (
        2_500_000,
        1,
        "rfaab_1_4_3_1_1",
    )


@pytest.mark.parametrize(
    "ablation,check",
    [
        ("none", lambda c: c.relabel == "rfaab_1_4_3_1_1" and c.selector.cutoff and c.selector.go_explore),
        ("no_rfaab", lambda c: c.relabel == "future_4" and c.selector.cutoff),
        ("no_cutoff", lambda c: not c.selector.cutoff and c.selector.go_explore),
        ("no_go_explore", lambda c: c.selector.cutoff and not c.selector.go_explore),
    ],
)
def test_ablations_switch_one_feature_each(ablation, check):
    assert check(_compose(["+experiment=paper_ablation_pointmaze", f"ablation={ablation}"]))


def test_search_spaces_are_the_appendixs():
    rfaab = _compose(["+experiment=search_rfaab_pointmaze"], hydra=True)
    sizes = _sweep_sizes(rfaab.hydra.sweeper.params)
    assert math.prod(sizes.values()) == 324 and rfaab.hydra.sweeper.n_trials == 32
    assert rfaab.relabel == "rfaab_1_4_3_1_1" and rfaab.train.objective == "mean_test_success"
    assert rfaab.hydra.sweeper.sampler._target_ == "optuna.samplers.GridSampler"  # distinct trials
    agent = _compose(["+experiment=search_agent_pointmaze"], hydra=True)
    sizes = _sweep_sizes(agent.hydra.sweeper.params)
    # the appendix's seven dimensions; without the warm-up (3 values) it is the 960 the appendix counts
    assert math.prod(sizes.values()) == 2880 and sizes["train.random_steps"] == 3
    assert agent.hydra.sweeper.n_trials == 96


def test_slurm_launcher_config():
    cfg = _compose(["hydra/launcher=slurm", "hydra.launcher.partition=gpu"], hydra=True)
    launcher = cfg.hydra.launcher
    assert launcher._target_.endswith("SlurmLauncher")
    assert (launcher.partition, launcher.gpus_per_node, launcher.cpus_per_task) == ("gpu", 1, 8)
    assert launcher.timeout_min > 0


def _load_train():
    spec = importlib.util.spec_from_file_location("train_script", ROOT / "train.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.train


TINY_RUN = [*SHORT_EPISODES, "train.total_steps=200", "train.relabel_warmup_steps=120", "train.eval_every=0"]


@pytest.mark.parametrize("preset", sorted(PRESETS))
def test_preset_short_real_run(tmp_path, preset):
    # each preset's own env, selector, density and relabeling, with a tiny agent and budget
    overrides = [f"+experiment={preset}", *TINY_RUN, "density.fit_samples=200"]
    overrides.append("train.checkpoint_replay=false")
    cfg, run_dir, _ = setup_run(_compose(overrides), tmp_path / "run", overrides)
    summary = _load_train()(cfg, run_dir)
    assert summary["env_steps"] == 200 and summary["optim_steps"] > 0
    saved = torch.load(run_dir / "checkpoint" / "state.pt", weights_only=False)["config"]
    assert saved["env"]["name"] == PRESETS[preset][0]


def multirun(tmp_path, *args):
    """Runs ``train.py -m`` with the tiny budget; returns its stdout and the configs of its jobs."""
    sweep = tmp_path / "sweep"
    proc = run(["-m", *TINY_RUN, *args, f"hydra.sweep.dir={sweep}"], tmp_path, timeout=400)
    jobs = [OmegaConf.load(d / ".hydra" / "config.yaml") for d in sweep.iterdir() if (d / ".hydra").exists()]
    return proc.stdout, jobs


def test_search_sweep_runs_distinct_trials(tmp_path):
    args = ("+experiment=[search_rfaab_pointmaze,cpu_pointmaze]", "train.eval_every=100")
    out, jobs = multirun(tmp_path, *args, "hydra.sweeper.n_trials=3")
    assert out.count("done: pointmaze / mega / ddpg, 200 env steps") == 3, out[-2000:]
    assert len({tuple(job.search.values()) for job in jobs}) == 3  # three distinct rfaab configurations
    results = yaml.safe_load((tmp_path / "sweep" / "optimization_results.yaml").read_text())
    names = ("real", "future", "actual", "achieved", "behavioural")
    assert set(results["best_params"]) == {f"search.{k}" for k in names}


def test_agent_search_sweep_runs(tmp_path):
    out, jobs = multirun(tmp_path, "+experiment=search_agent_pointmaze", "hydra.sweeper.n_trials=2")
    assert out.count("done: pointmaze / mega /") == 2 and len(jobs) == 2, out[-2000:]
    assert (tmp_path / "sweep" / "optimization_results.yaml").exists()


def test_ablation_preset_multirun(tmp_path):
    # the preset's own sweep (4 ablations), one seed, through the joblib launcher
    launcher = ("hydra/launcher=joblib", "hydra.launcher.n_jobs=2")
    out, jobs = multirun(tmp_path, "+experiment=cpu_ablation_pointmaze", "seed=0", *launcher)
    assert out.count("done: pointmaze / mega / ddpg, 200 env steps") == 4, out[-2000:]
    assert {(c.relabel, c.selector.cutoff, c.selector.go_explore) for c in jobs} == {
        ("rfaab_1_4_3_1_1", True, True),
        ("future_4", True, True),
        ("rfaab_1_4_3_1_1", False, True),
        ("rfaab_1_4_3_1_1", True, False),
    }


def test_submitit_launcher_runs_a_job(tmp_path):
    # submitit's local executor runs the job the way the SLURM one would (pickled task, own process)
    multirun(tmp_path, "env=pointmaze", "hydra/launcher=submitit_local")
    assert len(list((tmp_path / "sweep").glob("*/checkpoint/state.pt"))) == 1


def test_unknown_objective_is_one_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="train.objective='auc': choose one of test_success, best_"):
        setup_run(_compose(["train.objective=auc"]), tmp_path, [])


@pytest.mark.parametrize("fused,compiled", [(True, False), (False, True)])
def test_agent_kernel_and_compile_settings_reach_the_agent(fused, compiled):
    from torchrl_mega.training import compose_config, make_agent, make_eval_env

    cfg = compose_config("env=pointmaze", f"agent.fused_adam={fused}", f"agent.compile={compiled}")
    agent = make_agent(cfg, make_eval_env(cfg))
    group = agent.critic_optim.param_groups[0]
    assert (group["fused"] is True) is fused and (group["foreach"] is True) is not fused
    assert agent.compile_losses is compiled and callable(agent.compile)  # nn.Module.compile stays
