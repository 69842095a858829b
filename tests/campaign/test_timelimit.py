"""``run --hours H``: the estimates and the plan (which runs start, on how many cores), and a time-limited
runner end to end: it starts only the runs that end in time, gives a freed core to the last job, and at
the limit checkpoints the jobs, copies the results and says where each run stands."""

import json
import subprocess
import time

import pytest
import torch
import yaml

from tests.campaign.test_runner import TINY, _command, _env, states
from torchrl_mega.campaign import CampaignError, load_campaign, run_campaign
from torchrl_mega.campaign.timelimit import TimeLimit, estimate_seconds, plan_runs
from torchrl_mega.training import find_checkpoint


def fake_run(run_dir, speeds, *, finished=True, threads=None):
    """A run directory that logged ``{step: env steps/s}`` (and finished), on ``threads`` torch threads
    (``{step: threads}``; ``None``: no such log, as runs logged before it)."""
    scalars = run_dir / "logs" / "scalars"
    scalars.mkdir(parents=True)
    rows = "".join(f"{step},{speed}\n" for step, speed in speeds.items())
    (scalars / "env_steps_per_s.csv").write_text(rows)
    if threads is not None:
        (scalars / "torch_threads.csv").write_text("".join(f"{k},{v}\n" for k, v in threads.items()))
    (scalars / "test_success.csv").write_text("".join(f"{step},0.0\n" for step in speeds))
    if finished:
        summary = {"env_steps": max(speeds), "optim_steps": 1, "test_success": 0.0, "end": "budget"}
        (run_dir / "summary.json").write_text(json.dumps(summary))


def write_campaign(tmp_path, methods, seeds=((0,),)):
    path = tmp_path / "tiny.yaml"
    spec = {"name": "tiny", "overrides": TINY, "seeds": [list(s) for s in seeds], "methods": methods}
    path.write_text(yaml.safe_dump(spec))
    return path


def test_estimates_use_the_runs_own_speed_else_the_median_run_of_its_method_else_of_any(tmp_path):
    path = write_campaign(
        tmp_path,
        [{"name": "a", "overrides": ["selector=env"]}, {"name": "b", "overrides": ["selector=mega"]}],
        seeds=[[0, 1, 2, 3]],
    )
    campaign, runs = load_campaign(path), tmp_path / "runs"
    fake_run(runs / "a_s1", {100: 10.0, 200: 5.0})  # 30 s to step 200, then 5 steps/s
    fake_run(runs / "a_s2", {200: 20.0})  # 10 s to step 200, then 20 steps/s
    fake_run(runs / "a_s3", {200: 1.0})  # slowed by work beside it: 200 s, then 1 step/s
    fake_run(runs / "b_s0", {100: 1.0}, finished=False)
    assert estimate_seconds(campaign, campaign.run("a_s1"), 150, 400, runs) == 10 + 40
    # the median of a's runs (a_s1: 30 + 40, a_s2: 10 + 10, a_s3: 200 + 200), not the slowest
    assert estimate_seconds(campaign, campaign.run("a_s0"), 0, 400, runs) == 30 + 40
    assert estimate_seconds(campaign, campaign.run("b_s1"), 0, 300, runs) == 300  # b_s0's
    (runs / "b_s0" / "logs" / "scalars" / "env_steps_per_s.csv").write_text("")
    # the median of any method's: a_s1 30 + 20, a_s2 10 + 5, a_s3 200 + 100
    assert estimate_seconds(campaign, campaign.run("b_s1"), 0, 300, runs) == 30 + 20
    (tmp_path / "other").mkdir()
    other = load_campaign(write_campaign(tmp_path / "other", [{"name": "c"}]))
    assert estimate_seconds(other, other.runs[0], 0, 10, runs) is None  # nothing measured yet


def test_a_results_copy_from_another_machine_is_no_estimate(tmp_path):
    """The results folder is committed: its speeds may come from another machine (a slow VM's would keep
    every run from starting on a fast one)."""
    path = write_campaign(tmp_path, [{"name": "a", "overrides": ["selector=env"]}])
    campaign, runs, results = load_campaign(path), tmp_path / "runs", tmp_path / "results"
    fake_run(results / "a_s0", {200: 0.01}, finished=False)  # (its run directory is gone)
    assert estimate_seconds(campaign, campaign.run("a_s0"), 0, 400, runs) is None


def test_speeds_logged_on_two_threads_count_two_cores(tmp_path):
    """A run measured on two threads: its speed is two cores' (a seed after it was started on two cores
    with too little time, as if one core had run that fast)."""
    path = write_campaign(tmp_path, [{"name": "a", "overrides": ["selector=env"]}], seeds=[[0, 1]])
    campaign, runs = load_campaign(path), tmp_path / "runs"
    # 100 steps on 1 thread at 10 steps/s, then 300 on 2 threads at 15 steps/s (7.5 per core-second)
    fake_run(runs / "a_s0", {100: 10.0, 400: 15.0}, threads={100: 1, 400: 2})
    assert estimate_seconds(campaign, campaign.run("a_s0"), 100, 400, runs) == 40.0  # core-seconds
    assert estimate_seconds(campaign, campaign.run("a_s1"), 0, 400, runs) == 10 + 40
    assert estimate_seconds(campaign, campaign.run("a_s0"), 400, 700, runs) == 40.0  # at the newest speed
    # 50 core-seconds: it fits 30 s left on 2 cores (at best 25 s), not on one
    limit = TimeLimit(30 / 3600)
    assert limit.fits(50.0, cores=2) and not limit.fits(50.0)


def test_the_random_warm_up_is_no_speed_of_the_run(tmp_path):
    """The warm-up (uniform random actions, no learning) runs about twice as fast: a run that logged only
    its rows was taken for one that ends in time, started on both cores, then stopped as late."""
    path = write_campaign(tmp_path, [{"name": "a", "overrides": ["selector=env"]}], seeds=[[0, 1]])
    campaign, runs = load_campaign(path), tmp_path / "runs"
    fake_run(runs / "a_s0", {100: 10.0, 200: 5.0, 300: 4.0}, threads={100: 1, 200: 1, 300: 1})
    fake_run(runs / "a_s1", {100: 10.0}, finished=False)
    for run in ("a_s0", "a_s1"):
        (runs / run / ".hydra").mkdir()
        (runs / run / ".hydra" / "config.yaml").write_text(yaml.safe_dump({"train": {"random_steps": 100}}))
    # a_s1 logged only warm-up rows: a_s0's speeds after its warm-up (5 steps/s to 200, then 4)
    assert estimate_seconds(campaign, campaign.run("a_s1"), 100, 400, runs) == 20 + 25 + 25
    # a_s0: its warm-up counts at its first speed after it (longer than it took: never too short)
    assert estimate_seconds(campaign, campaign.run("a_s0"), 0, 300, runs) == 40 + 25
    (runs / "a_s0" / "logs" / "scalars" / "env_steps_per_s.csv").write_text("100,10.0\n")
    assert estimate_seconds(campaign, campaign.run("a_s1"), 100, 400, runs) is None  # nothing learnt yet


def test_the_plan_starts_what_ends_in_time_and_gives_idle_cores_to_the_runs_that_run():
    limit = TimeLimit(1.0)
    assert plan_runs([("a", None), ("b", None), ("c", None)], 2, limit) == {"a": 1, "b": 1}  # (probes)
    assert plan_runs([("a", 4000.0), ("b", 100.0), ("c", 100.0)], 2, limit) == {"b": 1, "c": 1}
    assert plan_runs([("a", 4000.0), ("b", 100.0)], 3, limit) == {"b": 3}
    assert plan_runs([("a", 100.0), ("b", 100.0)], 3, limit) == {"a": 2, "b": 1}
    assert plan_runs([("a", 6000.0), ("b", 3500.0)], 2, limit) == {"a": 2}  # could end on both cores
    assert plan_runs([("a", 9000.0)], 2, limit) == {}
    expired = TimeLimit(1.0, start=time.monotonic() - 3601)
    assert expired.expired() and plan_runs([("a", 1.0)], 2, expired) == {}
    with pytest.raises(ValueError, match="--hours=0: must be a positive number of hours"):
        TimeLimit(0)


def test_hours_needs_the_joblib_launcher(tmp_path):
    campaign = load_campaign(write_campaign(tmp_path, [{"name": "a"}]))
    with pytest.raises(CampaignError, match="--hours needs the joblib launcher"):
        run_campaign(campaign, tmp_path / "r", tmp_path / "res", launcher=["hydra/launcher=slurm"], hours=1)
    assert not (tmp_path / "r").exists()  # nothing written


def test_a_time_limited_runner_starts_what_fits_gives_the_freed_core_and_checkpoints_at_the_limit(tmp_path):
    long = ["selector=env", "train.total_steps=1000000", "train.buffer_size=2000", "train.log_every=1000000"]
    path = write_campaign(
        tmp_path,
        [
            {"name": "long", "overrides": long},  # runs until the limit (long_s1's speed says it fits)
            {"name": "short", "overrides": ["selector=env"]},  # 400 steps: ends first, its core freed
            {"name": "slow", "overrides": ["selector=env", "train.total_steps=1000000"]},  # cannot end
        ],
        seeds=[[0], [1]],
    )
    fake_run(tmp_path / "runs" / "long_s1", {100: 1e9})
    fake_run(tmp_path / "runs" / "slow_s1", {100: 100.0})
    fake_run(tmp_path / "runs" / "short_s1", {400: 100.0})
    hours = 100 / 3600
    more = ["--jobs", "2", "--hours", str(hours), "--poll", "1", "--sync-every", "1"]
    proc = subprocess.run(_command(path, *more), capture_output=True, text=True, timeout=480, env=_env())
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    log = (tmp_path / "runs" / "campaign.log").read_text()
    assert "start long_s0 (torch_threads=1)" in log and "start short_s0 (torch_threads=1)" in log
    assert "short_s0 ended: checkpointing long_s0 to plan again" in log
    assert "resume long_s0 (torch_threads=2)" in log  # the freed core
    assert "slow_s0" not in log.split("ends at its time limit")[0]  # never started
    assert states(path) == {
        "long_s0": "resumable",
        "short_s0": "finished",
        "slow_s0": "queued",
        "long_s1": "finished",
        "short_s1": "finished",
        "slow_s1": "finished",
    }
    last = proc.stdout.strip().splitlines()[-1]
    assert "ends at its time limit (2 min): 4 of 6 runs done; ended now: short_s0" in last
    assert "stopped with a checkpoint: long_s0 at env step " in last and "of 1,000,000" in last
    assert last.endswith("not started: slow_s0")
    # the results of the stopped job are copied, to its last logged step
    run, copy = tmp_path / "runs" / "long_s0", tmp_path / "results" / "long_s0"
    csv = "logs/scalars/test_success.csv"
    assert (copy / csv).read_text() == (run / csv).read_text() != ""
    assert yaml.safe_load((copy / "config.yaml").read_text())["torch_threads"] == 1  # as it started
    assert "SIGTERM" in (run / "job.log").read_text()
    state = torch.load(find_checkpoint(run) / "state.pt", weights_only=False, map_location="cpu")
    assert state["config"]["torch_threads"] == 2  # resumed on both cores
