"""``python -m torchrl_mega.campaign CAMPAIGN table COLUMN ...``: the numbers RESULTS quotes, from the results
folder alone: values at a step, window means, mean +- std over seeds, how each seed ended."""

import json

import pytest
import yaml

from torchrl_mega.campaign import CampaignError, campaign_table, load_campaign, parse_column
from torchrl_mega.campaign.__main__ import main


def _result(results, name, seed, rows, end=None, solved_at=None):
    """A run's results copy: ``rows`` is ``{metric: {step: value}}``; ``end`` ("budget" / "solved") or
    ``None`` (unfinished)."""
    run = results / name
    (run / ".hydra").mkdir(parents=True)
    (run / ".hydra" / "config.yaml").write_text(yaml.safe_dump({"seed": seed, "selector": {"name": "x"}}))
    (run / "logs" / "scalars").mkdir(parents=True)
    for metric, values in rows.items():
        text = "".join(f"{step},{value}\n" for step, value in values.items())
        (run / "logs" / "scalars" / f"{metric}.csv").write_text(text)
    if end is not None:
        steps = max(max(v) for v in rows.values())
        summary = {"env_steps": steps, "solved_at": solved_at, "end": end}
        (run / "summary.json").write_text(json.dumps(summary))


@pytest.fixture
def campaign(tmp_path):
    path = tmp_path / "c.yaml"
    methods = [
        {"name": "mega", "overrides": ["selector=mega"]},
        {"name": "her", "overrides": ["selector=env"]},
    ]
    path.write_text(yaml.safe_dump({"name": "c", "seeds": [[0, 1, 2]], "methods": methods}))
    results = tmp_path / "results"
    # mega: seed 0 solved at 200 (stopped there), seed 1 ran to its budget, seed 2 unfinished at 100
    _result(results, "mega_s0", 0, {"test_success": {100: 0.5, 200: 1.0}}, "solved", 200)
    _result(results, "mega_s1", 1, {"test_success": {100: 0.0, 200: 0.5, 300: 0.5}}, "budget")
    _result(results, "mega_s2", 2, {"test_success": {100: 0.25}})
    _result(results, "her_s0", 0, {"test_success": {100: 0.0, 200: 0.0, 300: 0.0}}, "budget")
    return load_campaign(path), results


def test_columns_are_values_at_a_step_window_means_and_ends_over_the_seeds(campaign):
    campaign, results = campaign
    table = campaign_table(
        campaign, results, ["test_success@100", "test_success@300", "test_success@0-300", "end"]
    )
    lines = table.splitlines()
    assert lines[0] == (
        "| method | seeds | test_success at 100 | test_success at 300 | test_success, mean 0-300 | end |"
    )
    assert lines[1] == "| --- | --- | --- | --- | --- | --- |"
    # at 100: all three seeds (0.5, 0.0, 0.25); at 300: seed 0 with its last value (solved at 200), seed 1;
    # seed 2 has not got there; the window needs the run to have reached its end
    assert lines[2] == (
        "| mega | 0, 1, 2 (at 100) | 0.25 +- 0.20 | 0.75 +- 0.25 | 0.54 +- 0.21 "
        "| solved at 200; budget (300); unfinished |"
    )
    assert lines[3] == "| her | 0 | 0.00 | 0.00 | 0.00 | budget (300) |"
    only = campaign_table(campaign, results, ["test_success"], methods=["her"]).splitlines()
    assert only[2:] == ["| her | 0 | 0.00 |"]


def test_malformed_columns_and_methods_are_one_line_errors(campaign):
    campaign, results = campaign
    for column, message in [
        ("test_sucess@100", "unknown metric 'test_sucess' (did you mean 'test_success'?)"),
        ("test_success@1x", "write METRIC, METRIC@STEP or METRIC@A-B"),
        ("test_success@300-100", "the window ends before it starts"),
        ("end@100", "'end' takes no step"),
    ]:
        with pytest.raises(CampaignError) as err:
            parse_column(column)
        assert str(err.value).startswith(f"table column {column!r}: ") and message in str(err.value)
    with pytest.raises(CampaignError, match=r"unknown method 'mgea' \(did you mean 'mega'\?\)"):
        campaign_table(campaign, results, ["end"], methods=["mgea"])
    with pytest.raises(CampaignError, match="no results of campaign c's runs yet"):
        campaign_table(campaign, results.parent / "empty", ["end"])


def test_the_cli_prints_the_table(campaign, capsys):
    campaign, results = campaign
    path = str(campaign.path)
    assert main([path, "table", "test_success@200", "--results-dir", str(results)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == "| method | seeds | test_success at 200 |" and out[3] == "| her | 0 | 0.00 |"
    assert main([path, "table", "tset_success", "--results-dir", str(results)]) == 2
    assert "did you mean 'test_success'?" in capsys.readouterr().err
    assert main([path, "table", "--hours", "1", "--results-dir", str(results)]) == 2
    assert capsys.readouterr().err == "error: --hours goes with run\n"
