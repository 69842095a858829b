"""Tests of the benchmarks/ scripts."""

import os
from pathlib import Path

from tests.forked import run_script

BENCHMARKS = Path(__file__).resolve().parents[2] / "benchmarks"


def run_benchmark(name: str, *args: str, timeout: float) -> str:
    """The stdout of ``python benchmarks/<name> <args>``; a non-zero exit fails the test."""
    proc = run_script(BENCHMARKS / name, args, cwd=os.getcwd(), env=os.environ, timeout=timeout)
    proc.check_returncode()  # (forked: see tests/forked.py)
    return proc.stdout
