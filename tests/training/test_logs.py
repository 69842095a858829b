"""Logs agree with the checkpoint: no step logged twice, no second run appending to a run's logs."""

import importlib.util
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir

from tests.training.conftest import CONF
from torchrl_mega.training import (
    ConfigError,
    RunGuard,
    make_logger,
    save_checkpoint,
    setup_run,
    truncate_scalar_logs,
)

ROOT = Path(__file__).resolve().parents[2]
TINY = [
    "env=pointmaze",
    "agent.hidden=[16,16]",
    "train.total_steps=400",
    "train.random_steps=200",
    "train.min_buffer=200",
    "train.batch_size=32",
    "train.eval_every=200",
    "train.eval_episodes=2",
    "train.eval_envs=2",
    "train.log_every=100",
    "train.checkpoint_every=200",
    "train.checkpoint_replay=false",
    "train.progress=false",
    "torch_threads=1",
]


def _compose(overrides):
    with initialize_config_dir(config_dir=CONF, version_base="1.3"):
        return compose("config", overrides=overrides)


def _steps(path: Path) -> list[int]:
    return [int(line.split(",")[0]) for line in path.read_text().splitlines()]


def test_truncation_drops_rows_after_the_step_and_a_cut_off_row(tmp_path):
    scalars = tmp_path / "logs" / "scalars"
    scalars.mkdir(parents=True)
    (scalars / "a.csv").write_text("100,0.5\n200,0.25\n300,0.125\n400,0.")  # killed mid-row
    (scalars / "b.csv").write_text("300,1.0\n")
    (scalars / "c.csv").write_text("100,1.0\n")
    assert truncate_scalar_logs(tmp_path / "logs", 200) == 3
    assert (scalars / "a.csv").read_text() == "100,0.5\n200,0.25\n"
    assert not (scalars / "b.csv").exists()  # nothing left: gone, as if never logged
    assert (scalars / "c.csv").read_text() == "100,1.0\n"
    assert sorted(p.name for p in scalars.iterdir()) == ["a.csv", "c.csv"]  # no temporary files left


def test_a_damaged_row_before_the_checkpoint_is_kept_and_named(tmp_path, caplog):
    # issue 27.18: a garbage row at 2000 of a run resumed at 3036 was dropped "written after env step 3036"
    scalars = tmp_path / "logs" / "scalars"
    scalars.mkdir(parents=True)
    rows = [f"{step},0.5\n".encode() for step in range(100, 3100, 100)]
    rows[19] = b"\x00\xff#garbage\n"  # the row of 2000, damaged (not even text)
    (scalars / "a.csv").write_bytes(b"".join(rows) + b"3100,0.5\nnot a row\n3200,0.")
    assert truncate_scalar_logs(tmp_path / "logs", 3036) == 3
    assert (scalars / "a.csv").read_bytes() == b"".join(rows)  # the run's record as it was, damage included
    warnings = [r.getMessage() for r in caplog.records]
    assert warnings == [
        f"{scalars / 'a.csv'}: line 20 (after the row of env step 1900) is not a 'step,value' row; kept",
        f"{scalars / 'a.csv'}: line 32 (after the row of env step 3100) is not a 'step,value' row; dropped",
        f"{tmp_path / 'logs'}: dropped 2 log rows written after env step 3036",  # 3100 and the cut-off one
    ]


def test_logger_of_a_resumed_run_starts_after_the_checkpoint(tmp_path):
    cfg = _compose(TINY)
    make_logger(cfg, tmp_path).log_scalar("x", 1.0, step=100)
    make_logger(cfg, tmp_path).log_scalar("x", 2.0, step=200)  # (no checkpoint yet: a run at step 0 ...)
    make_logger(cfg, tmp_path, step=100).log_scalar("x", 3.0, step=200)  # resumed at 100: 200 again
    assert (tmp_path / "logs" / "scalars" / "x.csv").read_text() == "200,3.0\n"  # ... started the logs anew


def test_fresh_run_into_a_run_directory_is_refused(tmp_path):
    save_checkpoint(tmp_path, {"config": {}})
    with pytest.raises(
        ConfigError, match=f"holds the checkpoint of an earlier run: continue it with resume={tmp_path}"
    ):
        setup_run(_compose(TINY), tmp_path, TINY)


def test_second_process_on_a_run_directory_is_refused(tmp_path):
    with RunGuard(tmp_path):
        with pytest.raises(ConfigError, match=r"is in use by another run \(pid \d+\)"):
            with RunGuard(tmp_path):
                pass
        with pytest.raises(ConfigError, match="is in use by another run"):
            setup_run(_compose(TINY), tmp_path, TINY)
    with RunGuard(tmp_path):  # released on exit
        pass


def _train_script():
    """``train.py`` as a module, to call its ``train`` in this process."""
    spec = importlib.util.spec_from_file_location("train_script", ROOT / "train.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_final_evaluation_is_logged_once(tmp_path):
    # total_steps a multiple of eval_every: the loop's evaluation at the last step is the final one
    module = _train_script()
    cfg, run_dir, _ = setup_run(_compose(TINY), tmp_path / "run", TINY)
    module.train(cfg, run_dir)
    scalars = run_dir / "logs" / "scalars"
    assert _steps(scalars / "test_success.csv") == [200, 400]
    for path in scalars.glob("*.csv"):
        steps = _steps(path)
        assert steps == sorted(set(steps)), path.name


def _rows(path: Path) -> dict[int, float]:
    return {
        int(step): float(value)
        for step, value in (line.split(",")[:2] for line in path.read_text().splitlines())
    }


def test_a_resumed_run_logs_the_episode_window_it_was_saved_with(tmp_path):
    # 4 envs of 50-step episodes: 4 end at env steps 200 and 400 each, none between the checkpoint at 400
    # and the row at 500: that row's intrinsic_success_last10 is the saved window's mean, not missing
    module = _train_script()
    first = [*TINY, "selector=mega"]
    cfg, run_dir, _ = setup_run(_compose(first), tmp_path / "run", first)
    module.train(cfg, run_dir)
    window = torch.load(run_dir / "checkpoint" / "state.pt", weights_only=False)["episodes"][
        "recent_intrinsic"
    ]
    assert len(window) == 8
    again = [f"resume={run_dir}", "train.total_steps=500", "train.checkpoint_replay=false"]
    cfg, run_dir, resume_from = setup_run(_compose(again), tmp_path / "hydra_out", again)
    module.train(cfg, run_dir, resume_from)
    rows = _rows(run_dir / "logs" / "scalars" / "intrinsic_success_last10.csv")
    assert rows[500] == pytest.approx(sum(window) / len(window))
