"""Command-line checks run before Hydra, so that bad input gets one clear line instead of a traceback.

The overrides are read with Hydra's own parser (sweeps, ``glob()``, ``range()``, ``shuffle()``, ``sort()``,
lists and ``+``/``++``/``~`` all as Hydra reads them); what it cannot parse is left to Hydra's own error.
What is checked is what Hydra would report as a traceback, or only after writing into the run directory:
group choices, ``relabel=`` names, missing Hydra plugins, ``resume=`` targets, and the run directory.
"""

from __future__ import annotations

import importlib.util
import re
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import ChoiceSweep, Glob, Override
from hydra.errors import HydraException

from torchrl_mega.replay import RFAABRatios
from torchrl_mega.training.checkpoint import MissingCheckpointError, find_checkpoint
from torchrl_mega.training.guard import run_dir_problem

# Hydra plugins some configs need, and the extra that installs them
PLUGINS = {
    "optuna": ("hydra_plugins.hydra_optuna_sweeper", "sweeps"),
    "joblib": ("hydra_plugins.hydra_joblib_launcher", "sweeps"),
    "submitit_slurm": ("hydra_plugins.hydra_submitit_launcher", "sweeps"),
    "submitit_local": ("hydra_plugins.hydra_submitit_launcher", "sweeps"),
    "slurm": ("hydra_plugins.hydra_submitit_launcher", "sweeps"),
}
_PRESET_PLUGIN = re.compile(r"override /hydra/(?:sweeper|launcher): *(\w+)")
_MULTIRUN = ("-m", "--multirun")


def check_overrides(argv: Sequence[str], conf_dir: str | Path) -> str | None:
    """Returns a one-line error for the first bad override in ``argv`` (or ``None`` if all look fine).

    Checks group choices against the files in ``conf_dir`` (every value of a sweep, a ``glob()`` against
    the options it matches), ``relabel=`` names against the rfaab grammar, the Hydra plugins that launchers,
    sweepers and presets need, ``resume=`` against the run directories on disk, and that the run (or sweep)
    directory can be written and, for a fresh run, does not hold an earlier run's checkpoint.
    """
    conf_dir = Path(conf_dir)
    groups = {p.name for p in conf_dir.iterdir() if p.is_dir() and p.name != "hydra"}
    parsed = [o for o in map(_parse, argv) if o is not None]
    for override in parsed:
        key = override.key_or_group
        values = _values(override)
        if key in groups:
            options = sorted(p.stem for p in (conf_dir / key).glob("*.yaml"))
            if isinstance(override.value(), Glob):  # a sweep over the options it matches
                values = override.value().filter(options)
                if not values:
                    return (
                        f"{override.input_line} matches none of {', '.join(options)} (files in conf/{key}/)"
                    )
            for value in values:
                if value not in options:
                    return (
                        f"unknown {key} {value!r}: choose one of {', '.join(options)} (files in conf/{key}/)"
                    )
                preset = (conf_dir / key / f"{value}.yaml").read_text()
                for plugin in _PRESET_PLUGIN.findall(preset):
                    if message := _missing_plugin(plugin):
                        return f"{key}={value}: {message}"
        elif key in ("hydra/launcher", "hydra/sweeper"):
            for value in values:
                if message := _missing_plugin(value):
                    return f"{key}={value}: {message}"
        elif key == "relabel":
            for value in values:
                try:
                    RFAABRatios.parse(value)
                except ValueError as err:
                    return str(err)
        elif key == "resume":
            for value in values:
                try:
                    find_checkpoint(value)
                except MissingCheckpointError as err:
                    return str(err)
    return _check_run_dir(parsed, multirun=any(arg in _MULTIRUN for arg in argv))


def _parse(arg: str) -> Override | None:
    if arg.startswith("-") or "=" not in arg:  # Hydra's flags (-m, --cfg job, ...) and their values
        return None
    try:
        return OverridesParser.create().parse_override(arg)
    except HydraException:  # Hydra reports its own parse errors
        return None


def _values(override: Override) -> list[str]:
    """The names an override gives its key: each of a sweep's and of a list's (not ``glob()``'s, which
    depend on the options, nor interpolations, which Hydra resolves)."""
    if override.is_delete():
        return []
    value: Any = override.value()
    if isinstance(value, ChoiceSweep):
        items = value.list
    elif isinstance(value, list | str):
        items = [value]
    else:  # glob(), range(), interval(), numbers, null
        return []
    flat = [v for item in items for v in (item if isinstance(item, list) else [item])]
    return [v for v in flat if isinstance(v, str) and v and "${" not in v]


def _check_run_dir(overrides: list[Override], *, multirun: bool) -> str | None:
    """Hydra reports a run directory it cannot create with a traceback, and a fresh run into an earlier
    run's directory would have Hydra overwrite that run's ``.hydra/`` record before ``train.py`` refuses it;
    a run directory in use by another process, likewise."""
    values = {o.key_or_group: o.value() for o in overrides if isinstance(o.value(), str)}
    key = "hydra.sweep.dir" if multirun else "hydra.run.dir"
    target = values.get(key, "")
    target = "" if "${" in target else target
    if target:
        try:  # what Hydra does first, and a file written into it
            Path(target).expanduser().mkdir(parents=True, exist_ok=True)
            with tempfile.TemporaryFile(dir=Path(target).expanduser()):
                pass
        except OSError as err:
            return f"{key}={target}: cannot write there ({err.strerror or err})"
    resume = values.get("resume", "")
    if resume and "${" not in resume:
        return run_dir_problem(Path(resume).expanduser().resolve(), fresh=False)
    if target and not multirun:  # (a sweep's jobs each have a directory of their own, checked by train.py)
        return run_dir_problem(Path(target).expanduser().resolve(), fresh=True)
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
