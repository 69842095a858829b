"""The campaign runner end to end, on a tiny campaign of two short PointMaze runs: it finishes them, copies
their results, skips them when started again, draws the figures from the results alone; it survives a
kill -9 of itself or of a job, restarts a lost run from scratch, and refuses a second runner."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from tests.forked import Forked, run_script
from tests.training.test_train import TINY as TRAIN_TINY
from torchrl_mega.campaign import CampaignError, campaign_states, load_campaign
from torchrl_mega.plotting.runs import read_scalars
from torchrl_mega.training.guard import lock_holder

ROOT = Path(__file__).resolve().parents[2]
# test_train's tiny agent on PointMaze: 2 envs of 50-step episodes, a checkpoint every 100 env steps
TINY = [*TRAIN_TINY[1:], "env=pointmaze", "train.eval_envs=2", "train.eval_episodes=2", "train.min_buffer=80"]
TINY += [
    "train.random_steps=80",
    "train.eval_every=100",
    "train.checkpoint_every=100",
    "train.total_steps=400",
]


@pytest.fixture
def campaign(tmp_path):
    path = tmp_path / "tiny.yaml"
    spec = {
        "name": "tiny",
        "overrides": TINY,
        "seeds": [[0]],
        "methods": [
            {"name": "mega", "label": "MEGA", "overrides": ["selector=mega"]},
            {"name": "her", "label": "HER", "overrides": ["selector=env"]},
        ],
        "figures": [
            {"name": "success", "title": "t", "methods": ["mega", "her"], "metrics": ["test_success"]},
            {
                "name": "hours",
                "title": "t",
                "methods": ["mega"],
                "metrics": ["cells_reached"],
                "x": "wall_clock",
            },
        ],
    }
    path.write_text(yaml.safe_dump(spec))
    return path


def _args(campaign, *more):
    tmp = campaign.parent
    dirs = ["--runs-dir", str(tmp / "runs"), "--results-dir", str(tmp / "results")]
    return [str(campaign), *more, *dirs]


def _command(campaign, *more):
    """The runner as a new interpreter (where a test needs a real process: rlimits, signals at start-up)."""
    return [sys.executable, "-m", "torchrl_mega.campaign", *_args(campaign, *more)]


def _env():
    return {**os.environ, "PYTHONPATH": str(ROOT), "OMP_NUM_THREADS": "1", "PYTHONWARNINGS": "ignore"}


# The runner is forked from this process (tests/forked.py: its imports done, no interpreter start-up); its
# joblib jobs are new interpreters, as in a real campaign.
def cli(campaign, *more, timeout=480):
    return run_script(
        "-m torchrl_mega.campaign", _args(campaign, *more), cwd=ROOT, env=_env(), timeout=timeout
    )


def start(campaign, *more):
    return Forked(
        "-m torchrl_mega.campaign",
        _args(campaign, "--jobs", "2", "--sync-every", "1", "--poll", "2", *more),
        cwd=ROOT,
        env=_env(),
        start_new_session=True,  # its own process group: killing the group is a reboot's kill
    )


def wait_for(condition, timeout=300):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if condition():
            return
        time.sleep(0.5)
    raise AssertionError("timed out")


def alive(pid):
    """Whether process ``pid`` exists and is no zombie (read from /proc: no signal is sent)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] not in "ZX"
    except (OSError, IndexError):
        return False


def checkpointed(run_dir):
    return lambda: any((run_dir / "checkpoints").glob("[0-9]*/MANIFEST.json"))


def campaign_log(campaign):
    return (campaign.parent / "runs" / "campaign.log").read_text()


def states(campaign):
    tmp = campaign.parent
    return {
        s.spec.name: s.state for s in campaign_states(load_campaign(campaign), tmp / "runs", tmp / "results")
    }


def assert_whole_run(run_dir, steps=400):
    """Every logged step once, up to the budget, and a summary."""
    for csv in (run_dir / "logs" / "scalars").glob("*.csv"):
        logged = [int(line.split(",")[0]) for line in csv.read_text().splitlines()]
        assert len(logged) == len(set(logged)), csv
    assert read_scalars(run_dir / "logs" / "scalars" / "test_success.csv").steps[-1] == steps
    assert json.loads((run_dir / "summary.json").read_text())["env_steps"] == steps


def test_runs_copy_results_skip_finished_runs_and_plot(campaign, tmp_path):
    proc = cli(campaign, "--jobs", "2")
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert states(campaign) == {"mega_s0": "finished", "her_s0": "finished"}
    for name in ("mega_s0", "her_s0"):
        assert_whole_run(tmp_path / "runs" / name)
        copy = tmp_path / "results" / name
        assert_whole_run(copy)  # the small artefacts, copied
        assert (copy / ".hydra" / "config.yaml").is_file() and (copy / "config.yaml").is_file()
        assert yaml.safe_load((copy / "config.yaml").read_text())["train"]["total_steps"] == 400
        assert (copy / "logs" / "scalars" / "cells_reached.csv").is_file()
        assert not list(copy.rglob("*.pt")) and not (copy / "checkpoints").exists()  # checkpoints stay out
    status = cli(campaign, "status")
    assert status.returncode == 0 and "mega_s0  finished at env step 400" in status.stdout
    # started again: nothing to do, nothing launched
    again = cli(campaign, "--jobs", "2")
    assert again.returncode == 0
    assert campaign_log(campaign).count("start mega_s0") == 1 and "resume" not in campaign_log(campaign)
    # the campaign file edited after the runs ended: a raised budget extends its run, another change is
    # reported and the run kept
    spec = yaml.safe_load(campaign.read_text())
    spec["methods"][0]["overrides"].append("train.total_steps=600")
    spec["methods"][1]["overrides"].append("agent.hidden=[32]")
    campaign.write_text(yaml.safe_dump(spec))
    status = cli(campaign, "status").stdout
    assert "mega_s0  finished at env step 400 (the campaign file changed since it was launched: " in status
    assert "train.total_steps=400 -> 600" in status and "agent.hidden=[16] -> [32]" in status
    edited = cli(campaign, "--jobs", "2")
    assert edited.returncode == 0, edited.stdout[-2000:] + edited.stderr[-2000:]
    assert (
        "extend mega_s0 from 400 to 600 env steps (the campaign file raised train.total_steps)"
        in edited.stdout
    )
    assert (
        "her_s0 ended with other settings than the campaign file now gives (agent.hidden=[16] -> [32]); kept"
        in (edited.stdout)
    )
    assert_whole_run(tmp_path / "runs" / "mega_s0", steps=600)
    assert_whole_run(tmp_path / "results" / "mega_s0", steps=600)
    assert "mega_s0  finished at env step 600\n" in cli(campaign, "status").stdout
    # the figures come from the results folder alone: the run directories may be gone
    os.rename(tmp_path / "runs", tmp_path / "runs.gone")
    assert states(campaign) == {"mega_s0": "finished", "her_s0": "finished"}  # the results say so
    plot = cli(campaign, "plot", "--out", str(tmp_path / "figures"))
    assert plot.returncode == 0, plot.stderr[-2000:]
    assert sorted(p.name for p in (tmp_path / "figures").iterdir()) == ["hours.png", "success.png"]
    # train.py resume= of a finished run says so, in the run's directory (no outputs/<date>/<time>/ here)
    (tmp_path / "cwd").mkdir()
    finished = tmp_path / "runs.gone" / "mega_s0"
    resume = subprocess.run(
        [sys.executable, str(ROOT / "train.py"), f"resume={finished}"],
        capture_output=True,
        text=True,
        timeout=300,
        env=_env(),
        cwd=tmp_path / "cwd",
    )
    assert resume.returncode == 0 and f"{finished} is finished: 600 env steps" in resume.stdout, resume.stderr
    assert list((tmp_path / "cwd").iterdir()) == []
    (tmp_path / "file").write_text("")
    unwritable = cli(campaign, "plot", "--out", str(tmp_path / "file" / "figures"))
    assert unwritable.returncode == 2 and unwritable.stderr.strip().splitlines()[-1].startswith(
        f"error: cannot write the figure {tmp_path / 'file' / 'figures' / 'success.png'} (Not a directory)"
    )


def test_restart_after_kill_9_of_the_runner_resumes_a_second_runner_is_refused_a_lost_run_restarts(
    campaign, tmp_path
):
    runner = start(campaign)
    try:
        wait_for(checkpointed(tmp_path / "runs" / "mega_s0"))
        # the worker processes the jobs run in (each job holds its run's lock)
        holders = lambda: [lock_holder(tmp_path / "runs" / name) for name in ("mega_s0", "her_s0")]  # noqa: E731
        wait_for(lambda: all(holders()))
        jobs = holders()
        assert all(jobs) and runner.pid not in jobs
        wait_for(
            lambda: (tmp_path / "results" / "her_s0" / "logs" / "scalars").is_dir()
        )  # copied at checkpoints
        os.kill(runner.pid, signal.SIGSTOP)  # (holding its lock: it must not finish before the second starts)
        second = cli(campaign, "--jobs", "1", timeout=300)
        assert second.returncode == 2
        assert f"campaign tiny is already being run (runner pid {runner.pid}" in second.stderr
        assert second.stderr.strip().splitlines()[-1].startswith("error: campaign tiny is already being run")
        os.kill(runner.pid, signal.SIGKILL)  # the runner alone
        runner.wait()
        # its workers end with it: a job still training checkpoints (as on SIGTERM), every worker exits
        wait_for(lambda: not any(alive(pid) for pid in jobs), timeout=180)
        assert set(states(campaign).values()) <= {"resumable", "finished"}
    finally:
        if runner.poll() is None:
            os.killpg(runner.pid, signal.SIGKILL)
    restarted = cli(
        campaign, "--jobs", "2", "--poll", "2"
    )  # waits for any job still holding a run, resumes the others
    assert restarted.returncode == 0, restarted.stdout[-3000:]
    assert states(campaign) == {"mega_s0": "finished", "her_s0": "finished"}
    for name in ("mega_s0", "her_s0"):
        assert_whole_run(tmp_path / "runs" / name)
    assert campaign_log(campaign).count("start mega_s0") == 1  # resumed or let finish, never started twice

    # a lost run: killed with its runner (a reboot), then its directory is gone; its results stay
    (tmp_path / "runs" / "her_s0" / "summary.json").unlink()
    (tmp_path / "results" / "her_s0" / "summary.json").unlink()
    import shutil

    shutil.rmtree(tmp_path / "runs" / "her_s0")
    assert states(campaign)["her_s0"] == "lost"
    assert "lost (its run directory is gone" in cli(campaign, "status").stdout
    again = cli(campaign, "--jobs", "2")
    assert again.returncode == 0
    assert "start her_s0 (lost)" in campaign_log(campaign)
    assert_whole_run(tmp_path / "runs" / "her_s0")
    assert_whole_run(tmp_path / "results" / "her_s0")


def test_kill_9_of_a_job_resumes_it(campaign, tmp_path):
    runner = start(campaign)
    try:
        run_dir = tmp_path / "runs" / "mega_s0"
        wait_for(checkpointed(run_dir))
        pid = lock_holder(run_dir)
        assert pid and pid != runner.pid
        os.kill(pid, signal.SIGKILL)
        assert runner.wait(timeout=300) == 0
    finally:
        if runner.poll() is None:
            os.killpg(runner.pid, signal.SIGKILL)
    assert "resume mega_s0" in campaign_log(campaign)
    assert states(campaign) == {"mega_s0": "finished", "her_s0": "finished"}
    for name in ("mega_s0", "her_s0"):
        assert_whole_run(tmp_path / "runs" / name)


def test_ctrl_c_stops_the_running_jobs_and_starts_no_queued_one(campaign, tmp_path):
    runner = start(campaign, "--jobs", "1")  # her_s0 waits in the launcher's queue behind mega_s0
    try:
        wait_for(checkpointed(tmp_path / "runs" / "mega_s0"))
        os.kill(runner.pid, signal.SIGINT)
        assert runner.wait(timeout=300) == 128 + signal.SIGINT
    finally:
        if runner.poll() is None:
            os.killpg(runner.pid, signal.SIGKILL)
    assert states(campaign) == {"mega_s0": "resumable", "her_s0": "queued"}
    assert (
        "not started: the campaign runner was stopped"
        in (tmp_path / "runs" / "her_s0" / "job.log").read_text()
    )
    again = cli(campaign, "--jobs", "2")  # the next runner forgets the stop
    assert again.returncode == 0 and states(campaign) == {"mega_s0": "finished", "her_s0": "finished"}
    assert_whole_run(tmp_path / "runs" / "her_s0")


def test_bad_campaign_input_is_one_line(tmp_path, campaign):
    with pytest.raises(CampaignError, match="unknown campaign 'nope': choose one of pointmaze"):
        load_campaign("nope")
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump({"methods": [{"name": "m", "overrides": ["selector=nope"]}]}))
    proc = cli(bad, "--jobs", "1", timeout=300)
    last = proc.stderr.strip().splitlines()[-1]  # (after gymnasium-robotics' import notice)
    assert proc.returncode == 2 and last.startswith(
        "error: run m_s0: unknown selector 'nope': choose one of "
    )
    assert not (tmp_path / "runs").exists()  # refused before anything is written


def test_cli_order_commands_and_override_errors_are_one_line(tmp_path, campaign, capsys):
    from torchrl_mega.campaign.__main__ import main

    dirs = ["--runs-dir", str(tmp_path / "runs"), "--results-dir", str(tmp_path / "results")]
    assert main([str(campaign), *dirs, "status"]) == 0  # the command after the options
    assert "campaign tiny (2 runs in " in capsys.readouterr().out
    assert main([str(campaign), "runn", *dirs]) == 2
    assert (
        capsys.readouterr().err
        == "error: unknown command 'runn' (did you mean 'run'? choose run, status, plot, table)\n"
    )
    assert main([str(campaign), "status", "--hours", "1", *dirs]) == 2
    assert capsys.readouterr().err == "error: --hours goes with run\n"
    typo = tmp_path / "typo.yaml"
    typo.write_text(yaml.safe_dump({"methods": [{"name": "m", "overrides": ["train.totl_steps=5"]}]}))
    assert main([str(typo), *dirs]) == 2
    assert capsys.readouterr().err == (
        "error: run m_s0: train.totl_steps: not a setting (did you mean train.total_steps? every setting "
        "with its default: torchrl_mega/config.py)\n"
    )
    assert not (tmp_path / "runs").exists() and not (tmp_path / "results").exists()  # nothing written
    (tmp_path / "file").write_text("")
    assert (
        main([str(campaign), "--runs-dir", str(tmp_path / "runs"), "--results-dir", str(tmp_path / "file")])
        == 2
    )
    assert capsys.readouterr().err.startswith(
        f"error: the results folder {tmp_path / 'file'} is a file, not a folder"
    )
    runs = ["--runs-dir", str(tmp_path / "file"), "--results-dir", str(tmp_path / "r")]
    assert main([str(campaign), *runs]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: the runs directory {tmp_path / 'file'} is a file, not a folder"), err
    assert not (tmp_path / "r").exists()


def test_the_pointmaze_campaign_lists_every_run_in_priority_order():
    campaign = load_campaign("pointmaze")
    names = [r.name for r in campaign.runs]
    first = ["mega", "her", "omega", "mega_no_go_explore", "mega_no_cutoff", "mega_future4", "mega_rnd"]
    first.append("mega_flow")
    later = ["diverse", "achieved", "minq", "goaldisc", "mep", "entropy_gain", "omega_entropy_gain"]
    expected = [f"{m}_s{s}" for s in (0, 1, 2) for m in first] + [
        f"{m}_s{s}" for s in (0, 1, 2) for m in later
    ]
    assert names == expected
    mep = campaign.run("mep_s0").overrides
    assert "selector=env" in mep and "train.mep=true" in mep and "train.stop_at_success=true" in mep
    assert campaign.runs[0].overrides[0] == "+experiment=cpu_pointmaze_solve"


def _two_runs(tmp_path, first, second):
    path = tmp_path / "two.yaml"
    methods = [{"name": "a", "overrides": first}, {"name": "b", "overrides": second}]
    path.write_text(yaml.safe_dump({"name": "two", "overrides": TINY, "seeds": [[0]], "methods": methods}))
    return path


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_a_disk_error_in_a_job_fails_its_run_in_one_line_and_the_others_go_on(tmp_path, jobs):
    import resource

    # files over 512 KiB are refused (EFBIG, as a full disk): run a's checkpoints (a large agent) cannot be
    # written, run b's (test_train's tiny agent) can
    big = ["selector=env", "agent.hidden=[256,256]"]
    path = _two_runs(tmp_path, big, ["selector=env"])
    limit = 512 * 1024
    proc = subprocess.run(
        _command(path, "--jobs", jobs),
        capture_output=True,
        text=True,
        timeout=480,
        env=_env(),
        preexec_fn=lambda: resource.setrlimit(resource.RLIMIT_FSIZE, (limit, limit)),
    )
    assert proc.returncode == 1, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert states(path) == {"a_s0": "failed", "b_s0": "finished"}
    assert "a_s0 failed: exit 1: error: checkpoint " in proc.stdout and "could not be written" in proc.stdout
    status = cli(path, "status").stdout
    assert "a_s0  failed: exit 1: error: checkpoint " in status
    log = campaign_log(path)
    assert log.count("start a_s0") == 1 and "launch ended early" not in log  # no worker died
    assert_whole_run(tmp_path / "runs" / "b_s0")


def test_ctrl_c_in_the_runners_first_seconds_is_one_line(tmp_path, campaign):
    for seconds in (1.0, 8.0):
        runner = subprocess.Popen(
            _command(campaign, "--jobs", "2"),
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            env=_env(),
            start_new_session=True,
        )
        try:
            time.sleep(seconds)
            os.killpg(runner.pid, signal.SIGINT)  # a terminal's Ctrl-C: the whole process group
            out, err = runner.communicate(timeout=120)
        finally:
            if runner.poll() is None:
                os.killpg(runner.pid, signal.SIGKILL)
        errors = [line for line in err.splitlines() if line.strip() and "gymnasium" not in line]
        assert runner.returncode == 130 and "Traceback" not in out + err, err[-3000:]
        assert len(errors) <= 1 and "stopped" in (out + err), (out, err)


def test_status_checks_checkpoints_and_the_results_copy(campaign, tmp_path):
    runs, results = tmp_path / "runs", tmp_path / "results"
    for number in ("000001", "000002"):  # both checkpoints of mega_s0 truncated
        checkpoint = runs / "mega_s0" / "checkpoints" / number
        checkpoint.mkdir(parents=True)
        (checkpoint / "state.pt").write_bytes(b"0" * 10)
        (checkpoint / "MANIFEST.json").write_text(json.dumps({"version": 1, "files": {"state.pt": [100, 0]}}))
    scalars = runs / "her_s0" / "logs" / "scalars"  # her_s0 finished; its results copy lacks the summary
    scalars.mkdir(parents=True)
    (scalars / "test_success.csv").write_text("400,0.5\n")
    (runs / "her_s0" / "summary.json").write_text(json.dumps({"env_steps": 400, "end": "budget"}))
    (results / "her_s0" / "logs" / "scalars").mkdir(parents=True)
    (results / "her_s0" / "logs" / "scalars" / "test_success.csv").write_text("400,0.5\n")
    status = cli(campaign, "status", timeout=300).stdout
    assert (
        "mega_s0  lost (no intact checkpoint (000002: state.pt has 10 bytes instead of 100; 000001: state.pt "
        "has 10 bytes instead of 100); results to env step ?): restarts from scratch"
    ) in status
    assert (
        "her_s0   finished at env step 400 (its results copy lacks summary.json: the runner copies it)"
        in status
    )


def test_a_run_resumed_in_the_worker_that_checkpointed_it_is_stopped_again(tmp_path):
    """joblib's workers outlive a launch: a run the runner checkpointed (to plan again) and resumed in the
    same worker has the same directory and pid; the runner's SIGTERM must reach it again (before, the
    runner was told to stop and the job ran on)."""
    from torchrl_mega.campaign.runner import JobStopper

    run_dir, count = tmp_path / "run", tmp_path / "sigterms"
    worker = (  # a job: holds the run's lock, counts its SIGTERMs
        "import signal, sys, time\nfrom pathlib import Path\n"
        "from torchrl_mega.training.guard import acquire_lock\n"
        f"acquire_lock(Path({str(run_dir)!r}))\n"
        f"count = Path({str(count)!r})\n"
        "signal.signal(signal.SIGTERM, lambda *_: count.write_text(str(int(count.read_text() or 0) + 1)))\n"
        "count.write_text('0')\n"
        "while True:\n    time.sleep(0.05)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", worker], cwd=ROOT)
    try:
        deadline = time.monotonic() + 60
        while not (count.is_file() and lock_holder(run_dir) == proc.pid):
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.05)

        def sigterms(n: int, wait: float = 10.0) -> bool:
            deadline = time.monotonic() + wait
            while count.read_text() != str(n) and time.monotonic() < deadline:
                time.sleep(0.05)
            return count.read_text() == str(n)

        stop = JobStopper()
        stop(run_dir)
        stop(run_dir)  # the job is checkpointing: a second SIGTERM would stop it without one
        assert sigterms(1) and not sigterms(2, wait=1.0)
        stop.new_launch()  # the run is resumed in the same worker
        stop(run_dir)
        assert sigterms(2)
    finally:
        proc.kill()
        proc.wait()
