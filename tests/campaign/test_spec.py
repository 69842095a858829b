"""Campaign files: the run order (priority, seed stage, method order) and the shipped campaigns."""

import pytest

from torchrl_mega.campaign import CampaignError, load_campaign


def write(tmp_path, text):
    path = tmp_path / "c.yaml"
    path.write_text(text)
    return path


def test_runs_go_by_priority_then_seed_stage_then_method_order(tmp_path):
    path = write(
        tmp_path,
        """
seeds: [[0], [1]]
methods:
  - {name: late, overrides: [selector=minq], priority: 1}
  - {name: a, overrides: [selector=mega]}
  - {name: b, overrides: [selector=env]}
""",
    )
    runs = [r.name for r in load_campaign(path).runs]
    assert runs == ["a_s0", "b_s0", "a_s1", "b_s1", "late_s0", "late_s1"]


def test_a_priority_that_is_not_an_integer_is_one_line(tmp_path):
    path = write(tmp_path, "methods:\n  - {name: a, priority: high}\n")
    with pytest.raises(CampaignError, match=r"methods\[0\].priority must be an integer"):
        load_campaign(path)


def test_the_pointmaze_campaign_runs_the_eight_to_750k_first():
    campaign = load_campaign("pointmaze")
    eight = ["mega", "her", "omega", "mega_no_go_explore", "mega_no_cutoff", "mega_future4", "mega_rnd"]
    eight.append("mega_flow")
    names = [r.name for r in campaign.runs]
    assert names[:16] == [f"{m}_s0" for m in eight] + [f"{m}_s1" for m in eight]
    assert all("train.total_steps=750000" in r.overrides for r in campaign.runs)


def test_the_exploration_campaign_is_27_runs_of_cpu_pointmaze_to_150k():
    campaign = load_campaign("pointmaze_explore")
    assert len(campaign.runs) == 27 and campaign.runs[0].overrides[0] == "+experiment=cpu_pointmaze"
    assert "cell_entropy" in campaign.figures[-1].metrics


@pytest.mark.parametrize(
    ("text", "message"),
    [
        # item 10: a misspelt key anywhere, an unknown metric
        (
            "methods:\n  - {name: mega, overides: [selector=mega]}\n",
            r"methods\[0\] \(mega\): unknown entry "
            r"'overides' \(did you mean 'overrides'\?\); it has name, label, overrides, priority$",
        ),
        (
            "methods: [{name: a}]\nfigures:\n  - {name: f, methods: [a], metrics: [cutoff], colour: red}\n",
            r"figures\[0\] \(f\): unknown entry 'colour' ",
        ),
        (
            "methods: [{name: a}]\nfigures:\n  - {name: f, methods: [a], metrics: [test_sucess]}\n",
            r"figures\[0\].metrics: unknown metric 'test_sucess' \(did you mean 'test_success'\?\)",
        ),
        (
            "methods: [{name: a}]\nfigures:\n  - {name: f, methods: [b], metrics: [test_success]}\n",
            r"figures\[0\].methods: 'b' is no method of this campaign",
        ),
        ("methds: [{name: a}]\n", r"unknown entry 'methds' \(did you mean 'methods'\?\)"),
        # item 15: malformed files
        ("seeds: []\nmethods: [{name: a}]\n", r"seeds must be a list of non-empty seed lists"),
        ("seeds: [[]]\nmethods: [{name: a}]\n", r"seeds must be a list of non-empty seed lists"),
        (
            "methods: [{name: a}]\nfigures:\n  - {methods: [a], metrics: [test_success]}\n",
            r"figures\[0\]: needs a name of letters",
        ),
        ("methods: [{name: a}]\nfigures: [figure3]\n", r"figures\[0\]: must be a mapping such as"),
        ("methods: [{name: a}]\nfigures: {name: f}\n", r"figures: must be a list, e.g. "),
        ("methods: {name: a}\n", r"methods: must be a list, e.g. "),
        ("- {name: a}\n", r"a campaign file is a mapping of name, experiment, .* \(this one is a list\)"),
        ("", r"a campaign file is a mapping of .* \(this one is empty\)"),
        ('name: "../../evil"\nmethods: [{name: a}]\n', r"name: needs a name of letters, digits"),
    ],
)
def test_every_malformed_entry_is_one_line(tmp_path, text, message):
    with pytest.raises(CampaignError, match=message) as err:
        load_campaign(write(tmp_path, text))
    assert "\n" not in str(err.value)


def test_every_metric_the_shipped_campaigns_and_the_labels_name_is_known():
    from torchrl_mega.campaign.spec import LOGGED_METRICS
    from torchrl_mega.plotting.curves import METRIC_LABELS

    assert set(METRIC_LABELS) <= LOGGED_METRICS
    assert {"cell_entropy", "cells_reached", "density_fits", "test_success"} <= LOGGED_METRICS
    for name in ("pointmaze", "pointmaze_explore"):
        assert load_campaign(name).figures
