"""benchmarks/mep_sampling.py runs at a tiny size and prints its table."""

import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[2] / "benchmarks" / "mep_sampling.py"


def test_tiny_run_prints_the_table():
    out = subprocess.run(
        [sys.executable, str(SCRIPT), "--size", "5000", "--rounds", "2", "--samples", "2"],
        capture_output=True,
        text=True,
        check=True,
        timeout=300,
    ).stdout
    rows = [line for line in out.splitlines() if line.startswith("| now |")]
    assert len(rows) == 2 and all(len(row.split("|")) == 6 for row in rows)
