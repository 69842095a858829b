"""PointMaze coverage figures and cells-reached curves from a real run's checkpointed replay buffer."""

import json

import numpy as np
import pytest
from tensordict import TensorDict

from tests.plotting.test_curves import build_multirun, cli, error_lines
from torchrl_mega.envs.pointmaze import cell_of, cells_reached
from torchrl_mega.plotting.coverage import (
    cells_reached_by_step,
    cells_reached_curve,
    load_replay_goals,
    plot_coverage,
)
from torchrl_mega.plotting.curves import PlotInputError, save_figure


@pytest.fixture(scope="session")
def mega_run(tmp_path_factory):
    return build_multirun(tmp_path_factory) / "2"  # selector=mega, seed=0


def test_replay_goals_are_in_env_step_order(mega_run):
    storage = mega_run / "checkpoint" / "replay" / "storage"
    n = json.loads((storage / "storage_metadata.json").read_text())["len"]
    goals = load_replay_goals(mega_run)
    assert len(goals) == n == 300  # all 300 env steps: every episode (50 steps) had ended
    # as the same set of transitions ...
    raw = TensorDict.load_memmap(storage)["next", "achieved_goal"][:n].numpy()
    assert sorted(map(tuple, raw.tolist())) == sorted(map(tuple, goals.achieved.tolist()))
    # ... where each step starts at the goal the previous step of its episode achieved
    same = goals.episode[1:] == goals.episode[:-1]
    np.testing.assert_array_equal(goals.start[1:][same], goals.achieved[:-1][same])
    assert np.all(np.diff(goals.episode) >= 0) and same.sum() == n - 6


def test_cells_reached_curve_is_monotone_and_in_range(mega_run):
    steps, cells = cells_reached_curve(mega_run, every=70)
    assert steps.tolist() == [70, 140, 210, 280, 300]
    assert np.all(np.diff(cells) >= 0) and cells.min() >= 1 and cells.max() <= 100
    goals = load_replay_goals(mega_run).achieved
    assert cells[-1] == cells_reached(goals)
    assert cells[0] == np.unique(cell_of(goals[:70])).size
    assert cells_reached_by_step(goals, [1]).tolist() == [1]
    with pytest.raises(ValueError, match="every must be positive"):
        cells_reached_curve(mega_run, every=0)


def test_coverage_figure_from_a_checkpoint(mega_run, tmp_path):
    fig = plot_coverage(mega_run, [100, 200, 300], trajectories=2)
    titles = [ax.get_title() for ax in fig.axes]
    cells = cells_reached_by_step(load_replay_goals(mega_run).achieved, [100, 200, 300])
    assert titles == [f"{s} env steps\n{c} / 100 cells" for s, c in zip((100, 200, 300), cells, strict=True)]
    assert fig.get_suptitle() == "mega on pointmaze, seed 0: achieved goals"
    # panel k scatters exactly the first 100 * k achieved goals
    for k, ax in enumerate(fig.axes, start=1):
        offsets = [c.get_offsets() for c in ax.collections if len(c.get_offsets()) > 1]
        assert len(offsets) == 1 and len(offsets[0]) == 100 * k
    out = save_figure(fig, tmp_path / "cov.png")
    assert out.stat().st_size > 10_000
    with pytest.raises(PlotInputError, match="step 301 is outside 1..300"):
        plot_coverage(mega_run, [100, 301])
    with pytest.raises(PlotInputError, match="no complete checkpoint"):
        plot_coverage(tmp_path)


def test_coverage_cli(mega_run, tmp_path):
    proc = cli(
        "coverage", str(mega_run), "--steps", "150", "300", "--every", "100", "--out", "c.png", cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "c.png").stat().st_size > 10_000
    _, cells = cells_reached_curve(mega_run, 100)
    assert f"env steps,cells reached\n100,{cells[0]}\n200,{cells[1]}\n300,{cells[2]}\n" in proc.stdout
    proc = cli("coverage", str(mega_run), "--steps", "1k", "--out", "d.png", cwd=tmp_path)
    assert proc.returncode == 2 and error_lines(proc.stderr) == [
        f"error: step 1,000 is outside 1..300 (the transitions in {mega_run}'s replay buffer)"
    ]
