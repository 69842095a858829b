"""The results copy under a disk that refuses it: one line naming the path, retried, no stray files."""

from pathlib import Path

from torchrl_mega.campaign import ResultsSync


def test_a_results_copy_the_disk_refuses_is_one_line_and_retried(tmp_path):
    run = tmp_path / "runs" / "mega_s0"
    (run / "logs" / "scalars").mkdir(parents=True)
    (run / "logs" / "scalars" / "test_success.csv").write_text("100,0.5\n")
    results = tmp_path / "results"
    results.mkdir()
    (results / "mega_s0").write_text("")  # where the copy's folder should be: writing into it fails
    heard: list[str] = []
    sync = ResultsSync({"mega_s0": run}, results, on_problem=heard.append)
    assert sync.sync() == [] and sync.sync() == []
    assert heard == [
        f"results copy: cannot write {results / 'mega_s0' / 'logs' / 'scalars'} (Not a directory); "
        "retried at the next pass"
    ]  # once
    assert sync.problem and str(results / "mega_s0") in sync.problem
    (results / "mega_s0").unlink()  # the disk is fixed: the next pass copies
    assert sync.sync() == ["mega_s0"] and sync.problem is None
    assert (results / "mega_s0" / "logs" / "scalars" / "test_success.csv").read_text() == "100,0.5\n"
    assert not [p for p in Path(results).rglob("*.tmp")]
