"""benchmarks/step_breakdown.py: train.py's phases measured from its own logs."""

import importlib.util
import os
from pathlib import Path

import pytest

from tests.forked import run_script

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "step_breakdown.py"


def test_breakdown_of_a_tiny_mega_run():
    spec = importlib.util.spec_from_file_location("step_breakdown", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    tiny = ["selector=mega", "agent.hidden=[16]", "train.batch_size=32", "train.num_envs=2"]
    tiny += ["env.max_episode_steps=40", "train.eval_envs=2", "train.eval_episodes=2"]
    tiny += ["density.fit_samples=200"]
    result = module.run_breakdown(
        "cpu_pointmaze", 300, warmup=100, interval=100, threads=1, overrides=tiny, timeout=240
    )
    shares = [result[p] for p in module.PHASES]
    assert sum(shares) == pytest.approx(1.0, abs=1e-3)
    # a MEGA run optimises, refits its KDE, relabels and selects goals in the measured steps
    assert all(result[p] > 0 for p in ("env", "selection", "relabel", "optimisation", "density"))
    assert result["steps_per_s"] > 0
    table = module.format_table({"tiny": result})
    assert "| optimisation |" in table and "| all but optimisation |" in table


def test_gpu_check_script_runs_on_cpu_with_a_tiny_agent():
    script = SCRIPT.parent / "gpu_check.py"
    tiny = ["agent.hidden=[16]", "train.batch_size=32", "train.num_envs=2", "env.max_episode_steps=40"]
    tiny += ["train.eval_envs=2", "train.eval_episodes=2", "density.fit_samples=200", "torch_threads=1"]
    args = ["--device", "cpu", "--steps-pointmaze", "300", "--steps-stack2", "300", "--warmup", "100"]
    args += ["--interval", "100", "--", *tiny]
    proc = run_script(script, args, cwd=os.getcwd(), env=os.environ, timeout=300)  # (forked: tests/forked.py)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "| PointMaze, MEGA | FetchStack2, OMEGA |" in proc.stdout
