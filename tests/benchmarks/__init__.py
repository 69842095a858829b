"""Tests of the benchmarks/ scripts."""

import subprocess
import sys
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


def run_benchmark(name: str, *args: str, timeout: float) -> str:
    """The stdout of ``python benchmarks/<name> <args>``; a non-zero exit fails the test."""
    command = [sys.executable, str(BENCHMARKS / name), *args]
    return subprocess.run(command, capture_output=True, text=True, timeout=timeout, check=True).stdout
