"""benchmarks/fault_injection.py: a tiny run killed -9 a few times (inside a save, in training and, where
strace is installed, at a rename system call), resumed each time, checked against an uninterrupted run."""

import importlib.util
import shutil
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "fault_injection.py"


def _module():
    spec = importlib.util.spec_from_file_location("fault_injection", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # its dataclasses look their module up
    spec.loader.exec_module(module)
    return module


def test_kills_resume_and_check_out_against_the_reference(tmp_path):
    module = _module()
    modes = ("checkpoint", "random", "rename") if shutil.which("strace") else ("checkpoint", "random")
    kills = len(modes)
    trials = module.run_faults(kills, 400, seed=0, modes=modes, workdir=tmp_path, timeout=300)
    # trials go on until `kills` kills have landed (a resume of a run already at its end has nothing to kill)
    landed = [t for t in trials[:-1] if t.cut != "ran to the end"]
    assert len(landed) == kills and trials[-1].mode == "final"
    assert [t.mode for t in trials[:-1]] == [modes[i % len(modes)] for i in range(len(trials) - 1)]
    assert all(t.ok for t in trials), module.format_table(trials)
    assert trials[-1].cut == "ran to the end" and trials[-1].env_steps == 400
    table = module.format_table(trials)
    assert "| # | kill | after s | cut |" in table and "0 trials with a failed check" in table
    for t in landed:  # a strace kill lands at a call the probe of the same process made on the run's files
        if t.mode == "rename":
            assert t.cut.startswith("rename") and str(tmp_path) not in t.cut and t.n >= 1

    # the checks catch what an interrupted run could get wrong, against the uninterrupted reference:
    reference = module.reference_of(tmp_path / "reference")
    run_dir = max(tmp_path.glob("run*"), key=lambda p: int(p.name[3:]))  # the run that finished
    assert module._compare_rows(run_dir, reference, upto=None) is None
    csv = run_dir / "logs" / "scalars" / "loss_critic.csv"
    rows = csv.read_text().splitlines(keepends=True)
    csv.write_text("".join([*rows[:2], rows[1], *rows[2:]]))  # a row logged twice
    assert "logged twice" in module._compare_rows(run_dir, reference, upto=None)
    csv.write_text("".join(rows[:1] + rows[2:]))  # a row lost
    assert "missing steps [" in module._compare_rows(run_dir, reference, upto=None)
    trial = module.Trial(0, "random")
    module.check(run_dir, trial, floor=400, reference=reference)
    assert "missing steps" in trial.failures["logs"]

    # and a lost checkpoint: damage the newest, and the older one it falls back on is flagged
    csv.write_text("".join(rows))
    newest = max((p for p in (run_dir / "checkpoints").iterdir() if p.name.isdigit()), key=lambda p: p.name)
    (newest / "state.pt").write_bytes(b"")
    trial = module.Trial(0, "random")
    module.check(run_dir, trial, floor=400, reference=reference)
    assert "is newer" in trial.failures["checkpoint"] or "went back" in trial.failures["checkpoint"]
