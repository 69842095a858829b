"""benchmarks/mep_sampling.py runs at a tiny size and prints its table."""

from tests.benchmarks import run_benchmark


def test_tiny_run_prints_the_table():
    out = run_benchmark("mep_sampling.py", "--size", "5000", "--rounds", "2", "--samples", "2", timeout=300)
    rows = [line for line in out.splitlines() if line.startswith("| now |")]
    assert len(rows) == 2 and all(len(row.split("|")) == 6 for row in rows)
