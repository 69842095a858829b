"""Pre-Hydra command-line checks: one clear line for unknown presets and missing Hydra plugins."""

import importlib.util
from pathlib import Path

from torchrl_mega.training import cli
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
