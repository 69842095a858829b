"""benchmarks/fault_injection.py: a tiny run killed -9 three times, resumed each time, checked each time."""

import importlib.util
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "fault_injection.py"


def _module():
    spec = importlib.util.spec_from_file_location("fault_injection", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_three_kills_resume_and_check_out(tmp_path):
    module = _module()
    trials = module.run_faults(3, 600, seed=0, max_delay=8.0, workdir=tmp_path, timeout=300)
    assert [t.mode for t in trials] == ["checkpoint", "random", "checkpoint", "final"]
    assert all(t.ok for t in trials), module.format_table(trials)
    assert trials[-1].cut == "ran to the end" and trials[-1].env_steps == 600
    table = module.format_table(trials)
    assert "| # | kill | after s | cut |" in table and "0 trials with a failed check" in table

    # the checks do catch a lost checkpoint: damage the newest, and the older one it falls back on is flagged
    run_dir = max(tmp_path.glob("run*"), key=lambda p: int(p.name[3:]))  # the run that finished
    newest = max((p for p in (run_dir / "checkpoints").iterdir() if p.name.isdigit()), key=lambda p: p.name)
    (newest / "state.pt").write_bytes(b"")
    trial = module.Trial(0, "random")
    module.check(run_dir, trial, floor=600)
    assert "is newer" in trial.failures["checkpoint"] or "went back" in trial.failures["checkpoint"]
