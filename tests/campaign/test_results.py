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


def test_a_damaged_row_in_the_run_never_replaces_a_good_results_copy(tmp_path):
    # a resume keeps (and names) a damaged row; the results copy must not take it over the good one
    import pytest

    from torchrl_mega.campaign import copy_results

    run, dest = tmp_path / "run", tmp_path / "copy"
    csv = Path("logs") / "scalars" / "test_success.csv"
    (run / csv.parent).mkdir(parents=True)
    (run / csv).write_text("100,0.5\n200,0.25\n")
    copy_results(run, dest)
    (run / csv).write_text("100,0.5\n#garbage\n200,0.25\n300,0.75\n")  # damaged at line 2
    with pytest.warns(UserWarning, match=r"line 2 is not an 'env_step,value' row.*results copy .* is kept"):
        copy_results(run, dest)
    assert (dest / csv).read_text() == "100,0.5\n200,0.25\n"  # the good copy stays
    (run / csv).write_text("100,0.5\n200,0.25\n300,0.75\n")  # repaired: copied again
    copy_results(run, dest)
    assert (dest / csv).read_text().endswith("300,0.75\n")
