"""SIGINT / SIGTERM stop a run after a whole step with a checkpoint; a requeued job continues it."""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from tests.forked import Forked
from tests.training.test_train import ROOT, run
from torchrl_mega.training import RunGuard

ARGS = [
    "env=pointmaze",
    "selector=env",
    "agent.hidden=[16,16]",
    "train.random_steps=200",
    "train.min_buffer=200",
    "train.batch_size=32",
    "train.eval_every=100",
    "train.eval_episodes=2",
    "train.eval_envs=2",
    "train.log_every=100",
    "train.checkpoint_every=100000",  # no checkpoint before the stop's
    "train.progress=false",
    "torch_threads=1",
]


def _steps(path: Path) -> list[int]:
    return [int(line.split(",")[0]) for line in path.read_text().splitlines()]


def _saved_steps(run_dir: Path) -> int:
    return torch.load(run_dir / "checkpoint" / "state.pt", weights_only=False)["progress"]["env_steps"]


@pytest.fixture(scope="module")
def stopped(tmp_path_factory):
    """A long run that got SIGTERM once it had logged past env step 300: ``(run dir, rc, stdout, stderr)``."""
    tmp = tmp_path_factory.mktemp("stopped")
    run_dir = tmp / "run"
    args = [*ARGS, "train.total_steps=1000000", f"hydra.run.dir={run_dir}"]
    # forked from this process (tests/forked.py: no interpreter start-up), its output kept
    proc = Forked(
        ROOT / "train.py", args, cwd=tmp, env={**os.environ, "PYTHONWARNINGS": "ignore"}, capture=True
    )
    log = run_dir / "logs" / "scalars" / "buffer_size.csv"
    deadline = time.time() + 200
    try:
        while not (log.exists() and any(s >= 300 for s in _steps(log))):
            if time.time() > deadline or proc.poll() is not None:
                pytest.fail("the run logged nothing past env step 300 in time: " + proc.output()[1][-2000:])
            time.sleep(0.5)
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    return run_dir, rc, *proc.output()


@pytest.fixture(scope="module")
def continued(stopped, tmp_path_factory):
    """The stopped run continued as a requeued SLURM job (its command again) to a budget that is a multiple of
    train.eval_every, after a log row was written past the checkpoint, as a kill leaves: ``(dir, steps)``."""
    run_dir = tmp_path_factory.mktemp("continued") / "run"
    shutil.copytree(stopped[0], run_dir, symlinks=True)
    with open(run_dir / "logs" / "scalars" / "buffer_size.csv", "a") as f:
        f.write(f"{_saved_steps(run_dir) + 50},12345.0\n")
    total = (_saved_steps(run_dir) // 100 + 2) * 100
    args = [*ARGS, f"train.total_steps={total}", "agent.lr=0.0005", f"hydra.run.dir={run_dir}"]
    proc = run(args, run_dir.parent, env={"SLURM_RESTART_COUNT": "1"})
    assert f"done: pointmaze / env / ddpg, {total} env steps" in proc.stdout
    return run_dir, total


def test_sigterm_saves_a_checkpoint_and_prints_the_resume_command(stopped):
    run_dir, rc, _, stderr = stopped
    assert rc == 128 + signal.SIGTERM and "Traceback" not in stderr
    steps = _saved_steps(run_dir)
    logged = _steps(run_dir / "logs" / "scalars" / "buffer_size.csv")
    assert steps >= max(logged) >= 300  # saved at the stop: no periodic checkpoint was due
    lines = [line for line in stderr.splitlines() if "resume=" in line]
    resume = f"continue with: python train.py resume={run_dir}"
    assert lines == [f"stopped: SIGTERM at env step {steps}, checkpoint saved; {resume}"]


def test_requeued_job_continues_where_it_stopped(stopped, continued):
    run_dir, total = continued
    state = torch.load(run_dir / "checkpoint" / "state.pt", weights_only=False)
    assert state["progress"]["env_steps"] == total and state["config"]["train"]["total_steps"] == total
    assert state["agent"]["actor_optim"]["param_groups"][0]["lr"] == 0.0005  # a resumable override applied


def test_logs_of_a_continued_run_hold_each_step_once(continued):
    run_dir, total = continued
    scalars = run_dir / "logs" / "scalars"
    for path in scalars.glob("*.csv"):
        steps = _steps(path)
        assert steps == sorted(set(steps)), path.name
    assert "12345.0" not in (scalars / "buffer_size.csv").read_text()  # the row after the checkpoint went
    assert _steps(scalars / "test_success.csv")[-2:] == [total - 100, total]  # the final evaluation: once


def test_fresh_run_into_a_run_directory_is_refused(stopped, tmp_path):
    run_dir = stopped[0]
    record = (run_dir / ".hydra" / "config.yaml").read_text()
    proc = run([*ARGS, "train.total_steps=5000", "seed=7", f"hydra.run.dir={run_dir}"], tmp_path, check=False)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr
    assert [line for line in proc.stderr.splitlines() if line.startswith("error:")] == [
        f"error: {run_dir} holds the checkpoint of an earlier run: continue it with resume={run_dir}, "
        "or give a new run another hydra.run.dir"
    ]
    assert (run_dir / ".hydra" / "config.yaml").read_text() == record  # refused before Hydra wrote anything


def test_resuming_a_finished_run_says_so(continued, tmp_path):
    run_dir, total = continued
    before = (run_dir / "logs" / "scalars" / "test_success.csv").read_text()
    proc = run([f"resume={run_dir}"], tmp_path)
    assert f"{run_dir} is finished: {total} env steps (train.total_steps={total})" in proc.stdout
    assert (
        f"to train it longer: python train.py resume={run_dir} train.total_steps=<more than {total}>"
        in proc.stdout
    )
    assert (run_dir / "logs" / "scalars" / "test_success.csv").read_text() == before


def test_sigint_is_a_stop_request_not_a_traceback(tmp_path):
    before = signal.getsignal(signal.SIGINT)  # Python's default_int_handler; SIG_IGN in a background job
    with RunGuard(tmp_path) as guard:
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(0.01)
        assert guard.stop_requested and guard.signum == signal.SIGINT
        stop = guard.stopped(123)
    assert (
        stop.exit_code == 130
        and f"SIGINT at env step 123, checkpoint saved; continue with: python train.py resume={tmp_path}"
        == str(stop)
    )
    assert signal.getsignal(signal.SIGINT) is before  # restored


def test_a_launchers_handler_runs_after_the_checkpoint(tmp_path):
    # submitit installs a SIGUSR2 handler that requeues the job and exits: it must come after our checkpoint
    calls = []
    previous = signal.signal(signal.SIGUSR2, lambda signum, frame: calls.append(signum))
    try:
        with RunGuard(tmp_path) as guard:
            os.kill(os.getpid(), signal.SIGUSR2)
            time.sleep(0.01)
            assert guard.stop_requested and calls == []
            stop = guard.stopped(5)
        stop.hand_over()
        assert calls == [signal.SIGUSR2]
    finally:
        signal.signal(signal.SIGUSR2, previous)


def test_second_signal_stops_at_once(tmp_path):
    script = (
        "import os, signal, sys, time\n"
        "from torchrl_mega.training import RunGuard\n"
        "with RunGuard(sys.argv[1]):\n"
        "    os.kill(os.getpid(), signal.SIGTERM)\n"
        "    time.sleep(0.1)\n"
        "    os.kill(os.getpid(), signal.SIGTERM)\n"
        "    time.sleep(5)\n"
        "print('not reached')\n"
    )
    proc = subprocess.run(
        [sys.executable, "-c", script, str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 128 + signal.SIGTERM and "not reached" not in proc.stdout
    assert "error: second SIGTERM: stopped at once; the last complete checkpoint is kept" in proc.stderr


@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="reads /proc/<pid>/maps")
@pytest.mark.parametrize("resume", [False, True])
def test_ctrl_c_during_start_up_is_one_line(tmp_path, resume):
    # SIGINT while train.py is still importing torch, before the run is built: no KeyboardInterrupt traceback
    args = [f"resume={tmp_path}/none"] if resume else [*ARGS, f"hydra.run.dir={tmp_path}/run"]
    proc = subprocess.Popen(
        [sys.executable, str(ROOT / "train.py"), *args],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    maps = Path(f"/proc/{proc.pid}/maps")
    deadline = time.time() + 60
    while proc.poll() is None and "libtorch" not in maps.read_text() and time.time() < deadline:
        time.sleep(0.01)
    proc.send_signal(signal.SIGINT)
    _, stderr = proc.communicate(timeout=60)
    what = "resumed; its checkpoint is unchanged" if resume else "started; nothing to resume"
    assert proc.returncode == 128 + signal.SIGINT and stderr == f"stopped before training {what}\n"
    assert not (tmp_path / "run").exists()


def test_ctrl_c_mid_training_prints_only_the_resume_command(tmp_path):
    # issue 27.16: after the checkpoint line, the SIGINT was handed on to train.py's own start-up handler,
    # which printed "stopped before training started; nothing to resume" as well
    run_dir = tmp_path / "run"
    proc = subprocess.Popen(
        [
            sys.executable,
            str(ROOT / "train.py"),
            *ARGS,
            "train.total_steps=1000000",
            f"hydra.run.dir={run_dir}",
        ],
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    log = run_dir / "logs" / "scalars" / "buffer_size.csv"
    deadline = time.time() + 200
    try:
        while not log.exists() and proc.poll() is None and time.time() < deadline:
            time.sleep(0.2)
        proc.send_signal(signal.SIGINT)
        _, stderr = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 128 + signal.SIGINT and "Traceback" not in stderr, stderr[-2000:]
    stopped = [line for line in stderr.splitlines() if "stopped" in line]
    steps = _saved_steps(run_dir)
    resume = f"continue with: python train.py resume={run_dir}"
    assert stopped == [f"stopped: SIGINT at env step {steps}, checkpoint saved; {resume}"]
