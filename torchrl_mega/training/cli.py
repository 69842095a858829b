"""Command-line checks run before Hydra, so that bad input gets one clear line instead of a traceback."""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Sequence
from pathlib import Path

from torchrl_mega.replay import RFAABRatios
from torchrl_mega.training.checkpoint import MissingCheckpointError, find_checkpoint

GROUPS = ("env", "agent", "selector", "density", "logger", "ablation", "experiment")
# Hydra plugins some configs need, and the extra that installs them
PLUGINS = {
    "optuna": ("hydra_plugins.hydra_optuna_sweeper", "sweeps"),
    "joblib": ("hydra_plugins.hydra_joblib_launcher", "sweeps"),
    "submitit_slurm": ("hydra_plugins.hydra_submitit_launcher", "sweeps"),
    "submitit_local": ("hydra_plugins.hydra_submitit_launcher", "sweeps"),
    "slurm": ("hydra_plugins.hydra_submitit_launcher", "sweeps"),
}


def _values(raw: str) -> list[str]:
    # Hydra sweeps: a,b,c ; choice(a,b) ; range(...) is only used for numbers
    raw = raw.strip()
    if raw.startswith("[") and raw.endswith("]"):  # +experiment=[a,b]: several configs of one group
        raw = raw[1:-1]
    for prefix in ("choice(", "glob("):
        if raw.startswith(prefix) and raw.endswith(")"):
            raw = raw[len(prefix) : -1]
    return [v.strip().strip("'\"") for v in raw.split(",") if v.strip()]


def check_overrides(argv: Sequence[str], conf_dir: str | Path) -> str | None:
    """Returns a one-line error for the first bad override in ``argv`` (or ``None`` if all look fine).

    Checks group choices against the files in ``conf_dir``, ``relabel=`` names against the rfaab grammar
    and ``resume=`` against the run directories on disk.
    """
    conf_dir = Path(conf_dir)
    for arg in argv:
        if arg.startswith("-") or "=" not in arg:
            continue
        key, raw = arg.split("=", 1)
        key = key.lstrip("+~")
        if key in GROUPS:
            options = sorted(p.stem for p in (conf_dir / key).glob("*.yaml"))
            for value in _values(raw):
                if value not in options:
                    return (
                        f"unknown {key} {value!r}: choose one of {', '.join(options)} (files in conf/{key}/)"
                    )
            if key == "experiment":
                for value in _values(raw):
                    text = (conf_dir / key / f"{value}.yaml").read_text()
                    needed = "optuna" if "override /hydra/sweeper: optuna" in text else None
                    if needed and (message := _missing_plugin(needed)):
                        return f"experiment={value}: {message}"
        elif key in ("hydra/launcher", "hydra/sweeper"):
            for value in _values(raw):
                if message := _missing_plugin(value):
                    return f"{key}={value}: {message}"
        elif key == "relabel":
            for value in _values(raw):
                try:
                    RFAABRatios.parse(value)
                except ValueError as err:
                    return str(err)
        elif key == "resume" and raw not in ("", "null", "None"):
            try:
                find_checkpoint(raw)
            except MissingCheckpointError as err:
                return str(err)
    return None


def _missing_plugin(name: str) -> str | None:
    if name not in PLUGINS:
        return None
    module, extra = PLUGINS[name]
    if importlib.util.find_spec(module) is None:
        return f"needs the Hydra plugin {module.split('.')[-1]}: pip install -e '.[{extra}]'"
    return None


def exit_on_bad_overrides(conf_dir: str | Path, argv: Sequence[str] | None = None) -> None:
    message = check_overrides(sys.argv[1:] if argv is None else argv, conf_dir)
    if message:
        print(f"error: {message}", file=sys.stderr)
        sys.exit(2)
