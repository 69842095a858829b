"""Pre-Hydra command-line checks: one clear line for unknown presets and missing Hydra plugins."""

import importlib.util
from pathlib import Path

import pytest

from torchrl_mega.training import RunGuard, cli, save_checkpoint
from torchrl_mega.training.cli import check_overrides

CONF = Path(__file__).resolve().parents[2] / "conf"


def test_known_presets_and_lists_of_them_pass():
    assert (
        check_overrides(["+experiment=[search_rfaab_pointmaze,cpu_pointmaze]", "ablation=no_cutoff"], CONF)
        is None
    )


def test_unknown_preset_in_a_list_is_named():
    message = check_overrides(["+experiment=[cpu_pointmaze,paper_nope]"], CONF)
    assert message.startswith("unknown experiment 'paper_nope': choose one of ")


def test_missing_plugin_names_the_extra(monkeypatch):
    real = importlib.util.find_spec
    monkeypatch.setattr(
        cli.importlib.util, "find_spec", lambda name: None if name.startswith("hydra_plugins") else real(name)
    )
    message = check_overrides(["+experiment=search_agent_pointmaze"], CONF)
    assert message == (
        "experiment=search_agent_pointmaze: needs the Hydra plugin hydra_optuna_sweeper: "
        "pip install -e '.[sweeps]'"
    )
    assert "hydra_submitit_launcher" in check_overrides(["hydra/launcher=slurm"], CONF)
    assert check_overrides(["hydra/launcher=basic"], CONF) is None


@pytest.mark.parametrize(
    "arg",
    [
        "selector=glob(*)",
        "selector=glob(m*)",
        "selector=glob(*,exclude=[env,minq])",
        "seed=range(0,3)",
        "selector=shuffle(mega,omega)",
        "selector=sort(omega,mega)",
        "selector=choice(mega,omega)",
        "relabel=future_4,real",
        "++train.total_steps=500",
        "~train.timing",
        "env=${oc.env:ENV,pointmaze}",
    ],
)
def test_valid_hydra_sweeps_and_overrides_pass(arg):
    assert check_overrides(["-m", arg], CONF) is None


def test_bad_names_inside_sweeps_are_named():
    assert check_overrides(["selector=mega,nope"], CONF).startswith("unknown selector 'nope'")
    assert check_overrides(["selector=shuffle(mega,nope)"], CONF).startswith("unknown selector 'nope'")
    message = check_overrides(["selector=glob(zz*)"], CONF)
    assert message.startswith("selector=glob(zz*) matches none of achieved, diverse")


def test_unwritable_run_directory_is_one_line(tmp_path):
    (tmp_path / "file").touch()
    message = check_overrides([f"hydra.run.dir={tmp_path}/file/run"], CONF)
    assert message == f"hydra.run.dir={tmp_path}/file/run: cannot write there (Not a directory)"
    message = check_overrides(["-m", f"hydra.sweep.dir={tmp_path}/file/sweep"], CONF)
    assert message.startswith(f"hydra.sweep.dir={tmp_path}/file/sweep: cannot write there")


def test_fresh_run_into_a_run_with_a_checkpoint_is_refused_before_hydra_writes(tmp_path):
    save_checkpoint(tmp_path, {"config": {}})
    message = check_overrides([f"hydra.run.dir={tmp_path}"], CONF)
    assert message.startswith(f"{tmp_path} holds the checkpoint of an earlier run: continue it with resume=")
    assert check_overrides([f"hydra.run.dir={tmp_path}", f"resume={tmp_path}"], CONF) is None
    with RunGuard(tmp_path):  # a run holds it: neither a resume nor a fresh run may start there
        assert "is in use by another run" in check_overrides([f"resume={tmp_path}"], CONF)
        assert "is in use by another run" in check_overrides([f"hydra.run.dir={tmp_path}"], CONF)
