"""The runner on real full and read-only file systems (a tmpfs mounted in a private user and mount namespace,
``unshare -rm``): a read-only or full runs directory at start, and a runs disk that fills up mid-run, are one
line naming the path, and the results copy keeps what ended."""

from __future__ import annotations

import shlex
import shutil
import subprocess
import sys

import pytest
import yaml

from tests.campaign.test_runner import ROOT, TINY, _env

pytestmark = pytest.mark.skipif(
    shutil.which("unshare") is None
    or subprocess.run(["unshare", "-rm", "true"], capture_output=True).returncode != 0,
    reason="needs unshare -rm (unprivileged user and mount namespaces) to mount a small tmpfs",
)


def _campaign(tmp_path, methods, figures=()):
    path = tmp_path / "tiny.yaml"
    spec = {"name": "tiny", "overrides": TINY, "seeds": [[0]], "methods": methods, "figures": list(figures)}
    path.write_text(yaml.safe_dump(spec))
    return path


def _in_namespace(tmp_path, campaign, mount: str, *more: str, then: str = "") -> subprocess.CompletedProcess:
    """Runs the campaign CLI (``more``; default: run it) after ``mount`` (a shell line: ``RUNS``, ``RESULTS``
    and ``OUT`` stand for ``tmp_path``'s runs, results and figures folders), then ``then`` (a shell line, in
    the same namespace: the tmpfs is gone once it ends)."""
    places = {name: tmp_path / name.lower() for name in ("RUNS", "RESULTS", "OUT")}
    for name in ("RUNS", "RESULTS", "OUT"):
        if name in mount:
            places[name].mkdir(exist_ok=True)
    cli = [sys.executable, "-m", "torchrl_mega.campaign", str(campaign), *(more or ("--jobs", "1"))]
    cli += ["--runs-dir", "RUNS", "--results-dir", "RESULTS"]
    script = f"{mount}\n{shlex.join(cli)}\necho rc=$?\n{then}"
    for name, path in places.items():
        script = script.replace(name, shlex.quote(str(path)))
    return subprocess.run(
        ["unshare", "-rm", "sh", "-c", script],
        capture_output=True,
        text=True,
        timeout=480,
        cwd=ROOT,
        env=_env(),
    )


def _rc(proc) -> int:
    return int(proc.stdout.rsplit("rc=", 1)[1].split()[0])


def _one_error(proc) -> str:
    assert "Traceback" not in proc.stdout + proc.stderr, proc.stderr[-3000:]
    errors = [line for line in proc.stderr.splitlines() if line.strip()]
    assert len(errors) == 1, proc.stderr[-3000:]
    return errors[0]


def test_a_read_only_runs_directory_is_one_line_naming_it(tmp_path):
    campaign = _campaign(tmp_path, [{"name": "her", "overrides": ["selector=env"]}])
    proc = _in_namespace(tmp_path, campaign, READ_ONLY.format("RUNS"))
    assert _rc(proc) == 2
    line = _one_error(proc)
    assert line == (
        f"error: cannot write to the runs directory {tmp_path / 'runs'} (Read-only file system): make it "
        "writable, free some space or choose another with --runs-dir"
    ), line
    assert "already being run" not in line
    assert not (tmp_path / "results").exists()  # nothing written


FULL = "mount -t tmpfs -o size=64k tmpfs {0} && (cat /dev/zero > {0}/fill 2>/dev/null; true)"
READ_ONLY = "mount -t tmpfs tmpfs {0} && mount -o remount,ro {0}"


@pytest.mark.parametrize("disk", ["read-only", "full"])
def test_a_read_only_or_full_results_folder_at_start_is_one_line_naming_it(tmp_path, disk):
    campaign = _campaign(tmp_path, [{"name": "her", "overrides": ["selector=env"]}])
    proc = _in_namespace(tmp_path, campaign, (READ_ONLY if disk == "read-only" else FULL).format("RESULTS"))
    assert _rc(proc) == 2
    why = "Read-only file system" if disk == "read-only" else "No space left on device"
    assert _one_error(proc) == (
        f"error: cannot write to the results folder {tmp_path / 'results'} ({why}): make it writable, free "
        "some space or choose another with --results-dir"
    )
    assert not (tmp_path / "runs").exists()  # nothing written


def test_plot_to_a_read_only_folder_is_one_line_naming_the_figure(tmp_path):
    figure = {"name": "success", "title": "t", "methods": ["her"], "metrics": ["test_success"]}
    campaign = _campaign(tmp_path, [{"name": "her", "overrides": ["selector=env"]}], [figure])
    # a committed run's results (the exploration campaign's HER seed 0)
    shutil.copytree(ROOT / "results" / "pointmaze_explore" / "her_s0", tmp_path / "results" / "her_s0")
    proc = _in_namespace(tmp_path, campaign, READ_ONLY.format("OUT"), "plot", "--out", "OUT")
    assert _rc(proc) == 2, proc.stdout[-2000:] + proc.stderr[-2000:]
    line = _one_error(proc)
    assert line.startswith(
        f"error: cannot write the figure {tmp_path / 'out' / 'success.png'} (Read-only file"
    )


def test_a_full_runs_disk_at_start_is_one_line_naming_it(tmp_path):
    campaign = _campaign(tmp_path, [{"name": "her", "overrides": ["selector=env"]}])
    proc = _in_namespace(tmp_path, campaign, FULL.format("RUNS"))
    assert _rc(proc) == 2
    assert _one_error(proc) == (
        f"error: cannot write to the runs directory {tmp_path / 'runs'} (No space left on device): make it "
        "writable, free some space or choose another with --runs-dir"
    )
    assert not (tmp_path / "results").exists()


def test_a_runs_disk_that_fills_mid_run_fails_the_run_in_one_line_and_keeps_the_results(tmp_path):
    # 2 MiB: the runner's files and the run's logs fit, the large agent's first checkpoint does not
    campaign = _campaign(tmp_path, [{"name": "big", "overrides": ["selector=env", "agent.hidden=[512,512]"]}])
    status = shlex.join([sys.executable, "-m", "torchrl_mega.campaign", str(campaign), "status"])
    status += " --runs-dir RUNS --results-dir RESULTS"
    proc = _in_namespace(tmp_path, campaign, "mount -t tmpfs -o size=2m tmpfs RUNS", then=status)
    assert _rc(proc) == 1, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert "Traceback" not in proc.stdout + proc.stderr, proc.stderr[-3000:]
    failed = [line for line in proc.stdout.splitlines() if "big_s0 failed:" in line]
    assert failed, proc.stdout[-3000:]
    assert failed[0].startswith("big_s0 failed: exit 1: error: checkpoint needs ") and failed[0].endswith(
        f"but {tmp_path / 'runs' / 'big_s0'} has 2 MiB free (no space left on device); there is no earlier "
        "checkpoint: free some space and start the run again"
    ), failed[0]
    status = proc.stdout.rsplit("rc=", 1)[1]  # what status says after it, on the same full disk
    assert (
        "  big_s0  failed: exit 1: error: checkpoint needs " in status
        and "(the next runner retries it)" in status
    )
    # the results copy, outside the full disk, has the run's logged rows
    assert (tmp_path / "results" / "big_s0" / "logs" / "scalars" / "env_steps_per_s.csv").stat().st_size > 0


def test_a_results_folder_that_fills_mid_run_is_one_line_and_the_run_goes_on(tmp_path):
    # 64 KiB: the start's check fits, the run's ~30 scalar CSVs (a page each) do not
    campaign = _campaign(tmp_path, [{"name": "her", "overrides": ["selector=env"]}])
    proc = _in_namespace(tmp_path, campaign, "mount -t tmpfs -o size=64k tmpfs RESULTS")
    assert _rc(proc) == 1 and "Traceback" not in proc.stdout + proc.stderr, proc.stderr[-3000:]
    copy = tmp_path / "results" / "her_s0"
    lines = proc.stdout.splitlines()
    assert f"results copy: cannot write {copy} (No space left on device); retried at the next pass" in lines
    assert (
        f"results not all copied: cannot write {copy} (No space left on device): free some space or make it "
        "writable, then run python -m torchrl_mega.campaign tiny again (it copies what is missing)"
    ) in lines
    assert "ended now: her_s0" in lines[-2]  # the run itself finished, in the runs directory
    assert (tmp_path / "runs" / "her_s0" / "summary.json").is_file()
