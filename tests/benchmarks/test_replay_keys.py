"""benchmarks/replay_keys.py: the default train.replay_keys store fewer fields and bytes than null."""

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "replay_keys.py"


def test_tiny_run_prints_both_rows():
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--size", "2000", "--batch", "64", "--repeats", "3"],
        capture_output=True,
        text=True,
        timeout=240,
        check=True,
    )
    rows = {
        line.split("|")[1].strip(): [cell.strip() for cell in line.split("|")[2:-1]]
        for line in proc.stdout.splitlines()
        if line.startswith("| train.replay_keys") or line.startswith("| null")
    }
    default, everything = rows["train.replay_keys (default)"], rows["null (everything)"]
    assert int(default[0]) == 14 and int(everything[0]) > int(default[0])  # 11 keys + 3 bookkeeping
    assert int(default[1]) < int(everything[1]) and float(default[2]) > 0
