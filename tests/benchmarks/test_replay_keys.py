"""benchmarks/replay_keys.py: the default train.replay_keys store fewer fields and bytes than null."""

from tests.benchmarks import run_benchmark


def test_tiny_run_prints_both_rows():
    stdout = run_benchmark("replay_keys.py", "--size", "2000", "--batch", "64", "--repeats", "3", timeout=240)
    rows = {
        line.split("|")[1].strip(): [cell.strip() for cell in line.split("|")[2:-1]]
        for line in stdout.splitlines()
        if line.startswith("| train.replay_keys") or line.startswith("| null")
    }
    default, everything = rows["train.replay_keys (default)"], rows["null (everything)"]
    assert int(default[0]) == 14 and int(everything[0]) > int(default[0])  # 11 keys + 3 bookkeeping
    assert int(default[1]) < int(everything[1]) and float(default[2]) > 0
