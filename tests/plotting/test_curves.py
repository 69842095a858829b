"""Learning-curve figures from a real (tiny) train.py multirun: discovery, grouping, seed statistics, CLI."""

import os
import statistics
import subprocess
from pathlib import Path

import numpy as np
import pytest
from matplotlib.collections import PolyCollection

from tests.forked import run_script
from torchrl_mega.plotting.__main__ import main, parse_steps
from torchrl_mega.plotting.curves import (
    DEFAULT_METRICS,
    PlotInputError,
    Series,
    align,
    compute_curves,
    curves_table,
    find_runs,
    group_runs,
    load_runs,
    mean_std,
    plot_curves,
    read_scalars,
    save_figure,
    smooth,
    tidy_table,
)

ROOT = Path(__file__).resolve().parents[2]
# 2 selectors x 2 seeds, 300 env steps each; density.entropy_every=20 makes MEGA log ag_entropy this early.
SWEEP = [
    "-m",
    "env=pointmaze",
    "selector=env,mega",
    "seed=0,1",
    "agent.hidden=[16]",
    "train.num_envs=2",
    "train.batch_size=32",
    "train.min_buffer=100",
    "train.random_steps=100",
    "train.eval_envs=2",
    "train.eval_episodes=2",
    "train.eval_every=100",
    "train.log_every=100",
    "train.total_steps=300",
    "train.progress=false",
    "density.entropy_every=20",
    "torch_threads=1",
]
_BUILT: dict[str, Path] = {}
ENV = {**os.environ, "PYTHONWARNINGS": "ignore", "OMP_NUM_THREADS": "1"}


def build_multirun(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The sweep directory of the tiny multirun, made once per session (shared with test_coverage)."""
    if "sweep" not in _BUILT:
        base = tmp_path_factory.mktemp("plotting_multirun")
        proc = run_script(
            ROOT / "train.py",
            [*SWEEP, f"hydra.sweep.dir={base / 'sweep'}"],
            cwd=base,
            timeout=300,
            env={**ENV, "HYDRA_FULL_ERROR": "0"},
        )
        assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
        _BUILT["sweep"] = base / "sweep"
    return _BUILT["sweep"]


@pytest.fixture(scope="session")
def multirun(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return build_multirun(tmp_path_factory)


def cli(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return run_script("-m torchrl_mega.plotting", args, cwd=cwd, timeout=120, env=ENV)


def error_lines(stderr: str) -> list[str]:
    """The ``error:`` lines of stderr (imports may print unrelated notices there), checking no traceback."""
    assert "Traceback" not in stderr, stderr
    return [line for line in stderr.splitlines() if line.startswith("error:")]


def hand_read(path: Path) -> dict[int, float]:
    """The CSV by hand: ``step -> value``, a re-logged step keeping its last value."""
    out = {}
    for line in path.read_text().splitlines():
        step, value = line.split(",")
        out[int(step)] = float(value)
    return out


def test_find_runs_in_a_multirun_and_in_run_dirs(multirun, tmp_path):
    runs = find_runs(multirun)
    assert [p.name for p in runs] == ["0", "1", "2", "3"]
    assert (multirun / "multirun.yaml").is_file()
    # a run directory itself, several paths, the parent of the sweep, duplicates dropped
    assert find_runs(multirun / "2") == [multirun / "2"]
    assert find_runs([multirun / "3", multirun / "1", multirun]) == [
        multirun / n for n in ("3", "1", "0", "2")
    ]
    assert find_runs(multirun.parent) == runs
    with pytest.raises(PlotInputError, match="no run directories under it"):
        find_runs(tmp_path)
    with pytest.raises(PlotInputError, match="no such directory"):
        find_runs(tmp_path / "missing")


def test_group_by_selector_gives_two_groups_of_two_seeds(multirun):
    runs = load_runs(multirun)
    groups = group_runs(runs, ["selector.name"])
    assert list(groups) == [("env",), ("mega",)]  # the sweep's order
    for members in groups.values():
        assert sorted(run.get("seed") for run in members) == [0, 1]
    assert [len(v) for v in group_runs(runs, ["selector.name", "seed"]).values()] == [1, 1, 1, 1]
    assert list(group_runs(runs, ["env.name"])) == [("pointmaze",)]
    assert list(group_runs(runs, [])) == [("0",), ("1",), ("2",), ("3",)]  # one group per run
    curves, _ = compute_curves(runs, ["selector.name", "env.name"], ["test_success"])
    assert [c.label for c in curves["test_success"]] == ["env / pointmaze", "mega / pointmaze"]
    with pytest.raises(PlotInputError, match=r"unknown config key 'selector\.nme'.*'selector' has: .*name"):
        group_runs(runs, ["selector.nme"])


@pytest.mark.parametrize("metric", ["loss_critic", "test_success", "ag_entropy"])
def test_aligned_mean_and_std_equal_a_hand_computation(multirun, metric):
    runs = load_runs(multirun)
    curves, _ = compute_curves(runs, ["selector.name"], [metric], strict=True)
    by_label = {c.label: c for c in curves[metric]}
    expected_labels = {"mega"} if metric == "ag_entropy" else {"env", "mega"}  # only MEGA estimates entropy
    assert set(by_label) == expected_labels
    for label, curve in by_label.items():
        seeds = [run for run in runs if run.get("selector.name") == label]
        logged = [hand_read(run.path / "logs" / "scalars" / f"{metric}.csv") for run in seeds]
        shared = sorted(set.intersection(*(set(d) for d in logged)))
        assert curve.steps.tolist() == shared and len(shared) >= 2
        for i, step in enumerate(shared):
            values = [d[step] for d in logged]
            assert curve.mean[i] == pytest.approx(statistics.fmean(values), rel=1e-12, abs=1e-12)
            assert curve.std[i] == pytest.approx(statistics.pstdev(values), rel=1e-9, abs=1e-12)
            assert curve.n[i] == 2
    if metric == "loss_critic":  # the seeds differ, so the band is not trivially zero
        assert any(c.std.max() > 0 for c in by_label.values())
    if metric == "test_success":  # 300 is logged twice (periodic and final eval): counted once
        assert curves[metric][0].steps.tolist() == [100, 200, 300]


def test_default_metrics_skip_what_no_run_logged(multirun):
    runs = load_runs(multirun)
    curves, skipped = compute_curves(runs, ["selector.name"])
    assert skipped == ["omega_alpha"]  # OMEGA's alpha: no OMEGA run here
    assert list(curves) == ["test_success", "intrinsic_success", "ag_entropy"]
    with pytest.raises(PlotInputError, match="unknown metric 'omega_alpha': no run logged it"):
        compute_curves(runs, ["selector.name"], ["test_success", "omega_alpha"], strict=True)
    with pytest.raises(PlotInputError, match="none of the metrics"):
        compute_curves(runs, ["selector.name"], ["omega_alpha"])


def test_align_modes_and_statistics_on_uneven_seeds():
    a = Series(np.array([0, 10, 20, 30]), np.array([0.0, 1.0, 2.0, 3.0]))
    b = Series(np.array([0, 5, 10, 20]), np.array([4.0, 5.0, np.nan, 8.0]))
    steps, v = align([a, b], "shared")
    assert steps.tolist() == [0, 20] and v.tolist() == [[0.0, 2.0], [4.0, 8.0]]
    steps, v = align([a, b], "interp")  # b: 10 lies between 5 (5.0) and 20 (8.0); 30 is outside b
    assert steps.tolist() == [0, 5, 10, 20]
    np.testing.assert_allclose(v, [[0.0, 0.5, 1.0, 2.0], [4.0, 5.0, 6.0, 8.0]])
    steps, v = align([a, b], "union")
    mean, std, n = mean_std(v)
    assert steps.tolist() == [0, 5, 10, 20, 30] and n.tolist() == [2, 1, 1, 2, 1]
    np.testing.assert_allclose(mean, [2.0, 5.0, 1.0, 5.0, 3.0])
    np.testing.assert_allclose(std, [2.0, 0.0, 0.0, 3.0, 0.0])
    _, sample_std, _ = mean_std(v, ddof=1)
    np.testing.assert_allclose(sample_std, [2.0 * np.sqrt(2), 0.0, 0.0, 3.0 * np.sqrt(2), 0.0])
    np.testing.assert_allclose(smooth(a, 1).values, [0.5, 1.0, 2.0, 2.5])


def test_read_scalars_tolerates_a_half_written_line(tmp_path):
    f = tmp_path / "m.csv"
    f.write_text("100,0.5\n200,0.25\n300,0.1\n200,0.75\n40")
    s = read_scalars(f)
    assert s.steps.tolist() == [100, 200, 300] and s.values.tolist() == [0.5, 0.75, 0.1]


def test_figure_has_a_panel_per_metric_with_bands_and_a_legend(multirun, tmp_path):
    curves, _ = compute_curves(load_runs(multirun), ["selector.name"], ["loss_critic", "ag_entropy"])
    fig = plot_curves(curves, legend_title="selector.name")
    axes = [ax for ax in fig.axes if ax.get_visible()]
    assert [ax.get_ylabel() for ax in axes] == ["Critic loss", "Achieved-goal entropy"]
    assert all(ax.get_xlabel() == "Environment steps" for ax in axes)
    bands = [c for c in axes[0].collections if isinstance(c, PolyCollection)]
    assert len(bands) == 2  # env and mega
    for band, curve in zip(bands, curves["loss_critic"], strict=True):
        y = band.get_paths()[0].vertices[:, 1]
        assert y.min() == pytest.approx((curve.mean - curve.std).min())
        assert y.max() == pytest.approx((curve.mean + curve.std).max())
    legend = fig.legends[0]
    assert [t.get_text() for t in legend.get_texts()] == ["env (2 runs)", "mega (2 runs)"]
    out = save_figure(fig, tmp_path / "fig" / "curves.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 10_000


def test_tables(multirun):
    runs = load_runs(multirun)
    rows = tidy_table(runs, ["selector.name", "seed"], ["test_success"])
    assert len(rows) == 4 * 3 and {r["selector.name"] for r in rows} == {"env", "mega"}
    curves, _ = compute_curves(runs, ["selector.name"], ["test_success"])
    assert [(r["group"], r["env_step"], r["n"]) for r in curves_table(curves)] == [
        (g, s, 2) for g in ("env", "mega") for s in (100, 200, 300)
    ]


def test_cli_end_to_end(multirun, tmp_path):
    proc = cli(
        "curves",
        str(multirun),
        "--group",
        "selector.name",
        "--metrics",
        "loss_critic",
        "test_success",
        "--out",
        "out/fig.png",
        "--table",
        "out/curves.csv",
        cwd=tmp_path,
    )
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "out" / "fig.png").stat().st_size > 10_000
    lines = (tmp_path / "out" / "curves.csv").read_text().splitlines()
    assert lines[0] == "metric,group,env_step,mean,std,n"
    curves, _ = compute_curves(load_runs(multirun), ["selector.name"], ["loss_critic", "test_success"])
    assert len(lines) - 1 == sum(c.steps.size for cs in curves.values() for c in cs)
    first = curves["loss_critic"][0]
    assert lines[1].split(",")[:3] == ["loss_critic", "env", str(first.steps[0])]
    assert float(lines[1].split(",")[3]) == pytest.approx(first.mean[0])
    assert "figure: out/fig.png (2 panels, 2 groups, 4 runs)" in proc.stdout


def test_cli_errors_are_one_line(multirun, tmp_path, capsys):
    proc = cli("curves", str(tmp_path), "--out", "x.png", cwd=tmp_path)
    assert proc.returncode == 2
    assert error_lines(proc.stderr) == [
        f"error: {tmp_path}: no run directories under it (a run directory has .hydra/config.yaml)"
    ]
    for args, needle in (
        (
            ["--metrics", "no_such_metric"],
            "error: unknown metric 'no_such_metric': no run logged it (logged: ",
        ),
        (
            ["--group", "selector.nme"],
            "error: unknown config key 'selector.nme': no run has it ('selector' has: ",
        ),
        (["--group", "nope"], "error: unknown config key 'nope': no run has it (top-level keys are: "),
    ):
        assert main(["curves", str(multirun), "--out", str(tmp_path / "y.png"), *args]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith(needle), err
    assert not (tmp_path / "x.png").exists() and not (tmp_path / "y.png").exists()
    assert [parse_steps(s) for s in ("50k", "1.5M", "2_500")] == [50_000, 1_500_000, 2_500]


def test_default_metrics_include_omegas_alpha_under_its_logged_name():
    # OMEGASelector.metrics() logs "omega_alpha" (checked in tests/selection/test_omega.py)
    assert "omega_alpha" in DEFAULT_METRICS
