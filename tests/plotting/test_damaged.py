"""A damaged or empty scalar file is a one-line error naming it, in both plotting commands (issue 27.18):
before, its garbage rows were skipped without a word and its run still counted as a seed."""

import pytest
import yaml

from torchrl_mega.campaign.__main__ import main as campaign_main
from torchrl_mega.plotting.__main__ import main as plotting_main
from torchrl_mega.plotting.runs import PlotInputError, read_scalars

GOOD = b"100,0.25\n200,0.5\n300,0.75\n"
DAMAGED = {
    "garbage row": (GOOD.replace(b"200,0.5", b"200;0.5"), "line 2 is not an 'env_step,value' row"),
    "binary row": (GOOD.replace(b"300,0.75", b"\x00\xff#3"), "line 3 is not an 'env_step,value' row"),
    "empty": (b"", "no 'env_step,value' row in it"),
}


def _results(root, damaged: bytes):
    """Two seeds of MEGA as a campaign's results copy: ``mega_s0`` intact, ``mega_s1`` with ``damaged``
    as its test_success.csv; returns that file."""
    for seed, rows in ((0, GOOD), (1, damaged)):
        run = root / f"mega_s{seed}"
        (run / ".hydra").mkdir(parents=True)
        (run / ".hydra" / "config.yaml").write_text(
            yaml.safe_dump({"selector": {"name": "mega"}, "seed": seed})
        )
        (run / "logs" / "scalars").mkdir(parents=True)
        (run / "logs" / "scalars" / "test_success.csv").write_bytes(rows)
    return root / "mega_s1" / "logs" / "scalars" / "test_success.csv"


@pytest.mark.parametrize("damage", list(DAMAGED))
def test_read_scalars_refuses_a_damaged_file_naming_it(tmp_path, damage):
    rows, reason = DAMAGED[damage]
    path = tmp_path / "m.csv"
    path.write_bytes(rows)
    with pytest.raises(PlotInputError) as err:
        read_scalars(path)
    assert str(err.value).startswith(f"{path}: {reason}") and "\n" not in str(err.value)
    path.write_bytes(GOOD + b"40")  # a live run's half-written last line is no damage
    assert read_scalars(path).steps.tolist() == [100, 200, 300]


@pytest.mark.parametrize("damage", list(DAMAGED))
def test_plotting_cli_names_the_damaged_file(tmp_path, capsys, damage):
    rows, reason = DAMAGED[damage]
    bad = _results(tmp_path / "runs", rows)
    out = tmp_path / "curves.png"
    assert (
        plotting_main(["curves", str(tmp_path / "runs"), "--metrics", "test_success", "--out", str(out)]) == 2
    )
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {bad}: {reason}"), err
    assert not out.exists()


@pytest.mark.parametrize("damage", list(DAMAGED))
def test_campaign_plot_names_the_damaged_file(tmp_path, capsys, damage):
    rows, reason = DAMAGED[damage]
    bad = _results(tmp_path / "results", rows)
    campaign = tmp_path / "tiny.yaml"
    figure = {"name": "success", "title": "t", "methods": ["mega"], "metrics": ["test_success"]}
    spec = {"name": "tiny", "seeds": [[0, 1]], "methods": [{"name": "mega"}], "figures": [figure]}
    campaign.write_text(yaml.safe_dump(spec))
    args = [str(campaign), "plot", "--results-dir", str(tmp_path / "results"), "--out", str(tmp_path / "fig")]
    assert campaign_main([*args, "--runs-dir", str(tmp_path / "runs")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: figure success: {bad}: {reason}"), err
    assert not (tmp_path / "fig").exists()
