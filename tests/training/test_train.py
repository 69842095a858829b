"""End to end: train.py runs, errors are one line, checkpoints resume, sweeps launch."""

import os
import signal
import time
from pathlib import Path

import pytest
import torch

from tests.forked import Forked, run_script

ROOT = Path(__file__).resolve().parents[2]
TINY = [
    "env=fetch_reach",
    "agent.hidden=[16]",
    "train.num_envs=2",
    "train.batch_size=32",
    "train.min_buffer=100",
    "train.random_steps=100",
    "train.eval_envs=5",
    "train.eval_episodes=5",
    "train.eval_every=200",
    "train.log_every=100",
    "train.progress=false",
    "torch_threads=1",
]

# TINY for any env, with 40-step episodes so that a few hundred env steps complete several of them
SHORT_EPISODES = [
    *TINY[1:],
    "env.max_episode_steps=40",
    "train.min_buffer=80",
    "train.random_steps=80",
    "train.eval_envs=2",
    "train.eval_episodes=2",
]


def run(args, cwd, timeout=240, check=True, env=None):
    """``python train.py *args`` in ``cwd``, forked from this process (its imports done: no start-up)."""
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "HYDRA_FULL_ERROR": "0", **(env or {})}
    proc = run_script(ROOT / "train.py", args, cwd=cwd, timeout=timeout, env=env)
    if check and proc.returncode != 0:
        raise AssertionError(proc.stdout[-3000:] + proc.stderr[-3000:])
    return proc


def test_short_run_writes_logs_and_checkpoint(tmp_path):
    proc = run([*TINY, "train.total_steps=300", f"hydra.run.dir={tmp_path}/run"], tmp_path)
    assert "done: fetch_reach / env / ddpg, 300 env steps" in proc.stdout
    scalars = tmp_path / "run" / "logs" / "scalars"
    logged = ("test_success", "loss_critic", "q_pred", "env_steps_per_s", "train_success")
    logged += ("desired_goal_coverage",)
    for name in logged:
        assert (scalars / f"{name}.csv").exists(), name
    state = torch.load(tmp_path / "run" / "checkpoint" / "state.pt", weights_only=False)
    # the first two 50-step episodes are stored at env step 100 (min_buffer): one step per env step from the
    # batch that brought them, i.e. 2 * 101 batches of 2 env steps
    assert state["progress"]["env_steps"] == 300 and state["progress"]["optim_steps"] == 202


@pytest.mark.parametrize(
    "arg,needle",
    [
        ("relabel=rfaab_1_4_3", "relabel='rfaab_1_4_3' is not a relabeling strategy"),
        ("env=no_such_env", "unknown env 'no_such_env'"),
        ("agent=sac", "unknown agent 'sac'"),
        ("resume=/no/such/run", "resume=/no/such/run: no such run directory"),
        ("env.id=NoSuchEnv-v0", "cannot make env 'NoSuchEnv-v0'"),
        ("selector=nope", "unknown selector 'nope'"),
        ("+experiment=paper_nope", "unknown experiment 'paper_nope'"),
        ("ablation=no_goexp", "unknown ablation 'no_goexp'"),
        ("train.replay_keys=[observation,actoin]", "train.replay_keys: ['actoin'] are not entries"),
        ("train.batch_size=abc", "train.batch_size=abc: Value 'abc' of type 'str' could not be converted"),
        ("+train.totl_steps=5", "train.totl_steps: not a setting (did you mean train.total_steps?"),
        ("train.num_envs=0", "train.num_envs=0: must be an integer >= 1"),
        ("train.total_steps=50", "train.total_steps=50 is less than one episode per training env"),
    ],
)
def test_bad_input_gets_one_clear_line(tmp_path, arg, needle):
    proc = run([*TINY, "train.total_steps=100", arg, f"hydra.run.dir={tmp_path}/run"], tmp_path, check=False)
    assert proc.returncode != 0
    lines = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and needle in lines[0], proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr


def test_kill_and_resume_loses_nothing(tmp_path):
    run_dir = tmp_path / "run"
    args = [*TINY, "train.total_steps=100000", "train.checkpoint_every=200", f"hydra.run.dir={run_dir}"]
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    proc = Forked(ROOT / "train.py", args, cwd=tmp_path, env=env)
    state_file = run_dir / "checkpoint" / "state.pt"
    deadline = time.time() + 200
    try:
        while time.time() < deadline:
            if state_file.exists():
                state = torch.load(state_file, weights_only=False)
                if state["progress"]["env_steps"] >= 400:
                    break
            time.sleep(1)
        else:
            pytest.fail("no checkpoint at 400 steps in time")
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    saved = torch.load(run_dir / "checkpoint" / "state.pt", weights_only=False)
    steps = saved["progress"]["env_steps"]
    # the resumed run restores exactly the saved state (checked by the test hook below), then trains on
    resumed = run([f"resume={run_dir}", f"train.total_steps={steps + 100}"], tmp_path)
    assert f"done: fetch_reach / env / ddpg, {steps + 100} env steps" in resumed.stdout
    final = torch.load(run_dir / "checkpoint" / "state.pt", weights_only=False)
    assert final["progress"]["optim_steps"] == saved["progress"]["optim_steps"] + 100
    assert final["progress"]["episodes"] >= saved["progress"]["episodes"] + 2
    assert (
        int(final["agent"]["modules"]["optim_steps"]) == int(saved["agent"]["modules"]["optim_steps"]) + 100
    )


def test_non_finite_loss_stops_with_one_line_and_keeps_last_checkpoint(tmp_path):
    run_dir = tmp_path / "run"
    args = [
        *TINY,
        "train.total_steps=1000",
        "train.min_buffer=200",
        "train.checkpoint_every=100",
        "agent.lr=1e30",
        "agent.grad_clip=null",
        "agent.clip_target=false",
        f"hydra.run.dir={run_dir}",
    ]
    proc = run(args, tmp_path, check=False)
    assert proc.returncode == 3
    lines = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and "non-finite loss" in lines[0], proc.stderr[-2000:]
    # what is kept, and the command that continues it with the advised fix (agent.lr may change on resume)
    assert lines[0].endswith(
        "the checkpoint of env step 100 is kept (checked before it was saved); continue it with a smaller "
        f"learning rate: python train.py resume={run_dir} agent.lr=1e+29"
    )
    state = torch.load(run_dir / "checkpoint" / "state.pt", weights_only=False)
    # optimisation starts at 200 stored transitions and fails at once: the checkpoint of step 100 survives
    assert state["progress"]["env_steps"] == 100 and state["progress"]["optim_steps"] == 0
    weights = [v for k, v in state["agent"]["modules"].items() if k.endswith("weight")]
    assert weights and all(torch.isfinite(w).all() for w in weights)


def test_diverged_weights_stop_the_run_before_an_env_or_a_checkpoint_sees_them(tmp_path):
    # lr=1e20: the first step leaves finite weights so large that the actor's LayerNorm overflows; its loss
    # was finite, and the next batch's actions are NaN (with one optimisation step per batch). The joint
    # order: in the sequential one the actor's loss against the just-diverged critic is NaN in that same
    # update (the non-finite-loss stop, tested above).
    run_dir = tmp_path / "run"
    args = [
        "agent.update_order=joint",
        "env=pointmaze",
        "agent.hidden=[16,16]",
        "train.num_envs=2",
        "train.optimize_every=2",
        "train.batch_size=32",
        "train.min_buffer=200",
        "train.random_steps=200",
        "train.total_steps=600",
        "train.checkpoint_every=100",
        "train.eval_every=0",
        "train.progress=false",
        "agent.lr=1e20",
        "torch_threads=1",
        f"hydra.run.dir={run_dir}",
    ]
    proc = run(args, tmp_path, check=False)
    assert proc.returncode == 3 and "Traceback" not in proc.stderr, proc.stderr[-3000:]
    lines = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(lines) == 1 and lines[0].startswith(
        "error: the actor's actions are not finite at env step 200 (its weights diverged); the checkpoint of "
        "env step 100 is kept"
    )
    # the divergent step came right before the checkpoint of step 200, which was not written
    assert torch.load(run_dir / "checkpoint" / "state.pt", weights_only=False)["progress"]["env_steps"] == 100


def test_unwritable_run_directory_is_one_line(tmp_path):
    (tmp_path / "file").touch()
    proc = run([*TINY, f"hydra.run.dir={tmp_path}/file/run"], tmp_path, check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert [line for line in proc.stderr.splitlines() if line.startswith("error:")] == [
        f"error: hydra.run.dir={tmp_path}/file/run: cannot write there (Not a directory)"
    ]


def test_glob_sweep_runs(tmp_path):
    # Hydra's glob() over the selector options (mi* matches minq only), which the pre-check once rejected
    args = ["-m", *SHORT_EPISODES, "env=pointmaze", "selector=glob(mi*)", "train.total_steps=160"]
    proc = run([*args, f"hydra.sweep.dir={tmp_path}/sweep"], tmp_path)
    assert proc.stdout.count("done: pointmaze / minq / ddpg, 160 env steps") == 1, proc.stdout[-2000:]


@pytest.mark.parametrize("launcher", ["basic", "joblib"])
def test_multirun_sweep(tmp_path, launcher):
    args = [
        "-m",
        *TINY,
        "seed=0,1",
        "agent=ddpg,td3",
        "train.total_steps=150",
        f"hydra/launcher={launcher}",
        f"hydra.sweep.dir={tmp_path}/sweep",
    ]
    if launcher == "joblib":
        args.append("hydra.launcher.n_jobs=2")
    proc = run(args, tmp_path, timeout=400)
    assert proc.stdout.count("done: fetch_reach") == 4, proc.stdout[-2000:]
    assert len(list((tmp_path / "sweep").glob("*/checkpoint/state.pt"))) == 4


@pytest.mark.parametrize(
    "env",
    [
        "pointmaze",
        "antmaze",
        "antmaze_small",
        "fetch_pick_and_place_hard",
        "fetch_pick_and_place_height",
        "fetch_stack2",
    ],
)
def test_paper_envs_run_through_train_py(tmp_path, env):
    # 40-step episodes keep the run short; everything else is the env's own config
    args = [f"env={env}", *SHORT_EPISODES, "train.total_steps=240", f"hydra.run.dir={tmp_path}/run"]
    proc = run(args, tmp_path)
    assert f"done: {env} / env / ddpg, 240 env steps" in proc.stdout


@pytest.mark.parametrize(
    "selector,density",
    [
        ("mega", "kde"),
        ("omega", "kde"),
        ("diverse", "kde"),
        ("achieved", "kde"),
        ("minq", "kde"),
        ("goaldisc", "kde"),
        ("entropy_gain", "kde"),
        ("omega", "flow"),
        ("mega", "rnd"),
    ],
)
def test_every_selector_and_density_pairing_trains(tmp_path, selector, density):
    args = [
        "env=pointmaze",
        f"selector={selector}",
        f"density={density}",
        *SHORT_EPISODES,
        "train.total_steps=400",
        "train.relabel_warmup_steps=200",
        f"hydra.run.dir={tmp_path}/run",
    ]
    proc = run(args, tmp_path)
    assert f"done: pointmaze / {selector} / ddpg, 400 env steps" in proc.stdout
    scalars = tmp_path / "run" / "logs" / "scalars"
    assert (scalars / "intrinsic_success.csv").exists()


def test_selector_models_run_from_the_first_env_step_before_any_update(tmp_path):
    # The reference calls every module's optimisation hook every optimize_every env steps from env step 1:
    # the KDE is refitted during the warm-up although the agent has not updated once (min_buffer not met).
    args = [
        *SHORT_EPISODES,
        "env=pointmaze",
        "selector=mega",
        "train.total_steps=200",
        "train.min_buffer=100000",
    ]
    proc = run([*args, "train.log_every=200", f"hydra.run.dir={tmp_path}/run"], tmp_path)
    assert "200 env steps, 0 optimisation steps" in proc.stdout
    fits = (tmp_path / "run" / "logs" / "scalars" / "density_fits.csv").read_text().split()
    state = torch.load(tmp_path / "run" / "checkpoint" / "state.pt", weights_only=False)
    assert state["schedule"]["calls"] == 200  # optimize_every 1 from the first env step
    # a fit on every call once the first episodes (40 steps, 2 envs) are stored, beside the forced first one
    assert float(fits[-1].split(",")[-1]) > 100


def test_during_the_random_warm_up_the_normaliser_sees_the_envs_goals(tmp_path):
    # The reference's policy is not asked to act during the random warm-up, so its normaliser sees the
    # states with the env's desired goal; MEGA's behavioural goals join the statistics only once it acts.
    args = [*SHORT_EPISODES, "env=pointmaze", "selector=mega", "train.total_steps=160"]
    run([*args, "train.random_steps=160", f"hydra.run.dir={tmp_path}/run"], tmp_path)
    state = torch.load(tmp_path / "run" / "checkpoint" / "state.pt", weights_only=False)
    extra = next(v for k, v in state["agent"]["modules"].items() if k.endswith("normalizer._extra_state"))
    assert int(extra["count"]) == 160  # every state acted on, (observation, goal) = 2 + 2 features
    # the env's goals lie in the far corner's goal region [8.5, 9.325]^2; MEGA's lie near the start
    assert bool((extra["mean"][2:] > 8.4).all()), extra["mean"]
