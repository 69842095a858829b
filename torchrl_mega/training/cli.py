"""Command-line checks run before Hydra, so that bad input gets one clear line instead of a traceback.

The overrides are read with Hydra's own parser (sweeps, ``glob()``, ``range()``, ``shuffle()``, ``sort()``,
lists and ``+``/``++``/``~`` all as Hydra reads them); what it cannot parse is left to Hydra's own error.
What is checked is what Hydra would report as a traceback, or only after writing into the run directory:
group choices, settings against their schemas (:mod:`torchrl_mega.config`: a misspelt or ``+``-added key,
a value of the wrong type), ``relabel=`` names, missing Hydra plugins, ``resume=`` targets, and the run
directory. An integral float given to an integer setting (``train.total_steps=1e6``) is passed on as the
integer (:func:`normalize_overrides`).
"""

from __future__ import annotations

import importlib.util
import re
import sys
import tempfile
import typing
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.override_parser.types import ChoiceSweep, Glob, Override
from hydra.errors import HydraException
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from torchrl_mega import config as schemas
from torchrl_mega.replay import RFAABRatios
from torchrl_mega.training.checkpoint import MissingCheckpointError, find_checkpoint
from torchrl_mega.training.factories import device_problem, number_problem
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
    choices = {o.key_or_group: _values(o) for o in parsed if o.key_or_group in groups}
    for override in parsed:
        key = override.key_or_group
        values = _values(override)
        if key not in groups and not override.is_hydra_override() and key not in ("resume", "hydra"):
            if message := _check_setting(override, choices):
                return message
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
    multirun = any(arg in _MULTIRUN for arg in argv)
    if message := _check_run_dir(parsed, multirun=multirun):
        return message
    if not any(o.key_or_group == "resume" for o in parsed):  # (a resume's config is its checkpoint's)
        return _check_composed(parsed, conf_dir)
    return None


def _check_composed(overrides: list[Override], conf_dir: Path) -> str | None:
    """The whole config each job would run, composed as Hydra will, through :func:`validate_config` (every
    range, the device, the env's arguments): one composition for the first value of every sweep, and one
    more for each further value of a sweep. Hydra's own errors are left to Hydra."""
    from torchrl_mega.training.factories import ConfigError, make_reward_fn, validate_config
    from torchrl_mega.training.setup import compose_config

    conf_options = {
        p.name: sorted(q.stem for q in p.glob("*.yaml")) for p in conf_dir.iterdir() if p.is_dir()
    }
    base, sweeps = [], []
    for override in overrides:
        if override.is_hydra_override() or override.key_or_group == "hydra":
            continue
        values = _sweep_values(override, conf_options.get(override.key_or_group, []))
        if values is None:
            base.append(override.input_line)
        elif values:  # (an interval is the sweeper's to sample: the default stands)
            base.append(values[0])
            sweeps.append((len(base) - 1, values[1:]))
    jobs = [base] + [base[:i] + [value] + base[i + 1 :] for i, values in sweeps for value in values]
    for job in jobs:
        try:
            cfg = compose_config(*job, conf_dir=conf_dir)
        except Exception:  # noqa: BLE001 - Hydra reports what it cannot compose, in its own words
            return None
        try:
            validate_config(cfg)
            if cfg.env.kwargs and not cfg.env.batched:  # an env taking **kwargs: does one accept them?
                make_reward_fn(cfg)
        except ConfigError as err:
            return str(err)
        except Exception:  # noqa: BLE001 - e.g. an env that does not build here: train.py reports it
            return None
    return None


def _sweep_values(override: Override, options: list[str]) -> list[str] | None:
    """Each value of a sweep as an override (``key=value``), or ``None`` for an override that is no sweep."""
    if not override.is_sweep_override():
        return None
    value = override.value()
    if isinstance(value, Glob):
        items = value.filter(options)
    else:
        try:
            items = list(override.sweep_string_iterator())
        except Exception:  # noqa: BLE001 - an interval: sampled by the sweeper
            return []
    return [f"{override.get_key_element()}={item}" for item in items]


def _schema_field(key: str, choices: dict[str, list[str]]) -> tuple[type | None, str, str | None]:
    """``(schema, its field, error)`` for a dotted key: the dataclass holding the setting (``None`` when the
    key is free-form or its group's option is not known here) or a one-line error for a key no schema has."""
    parts = key.split(".")
    schema: type = schemas.TrainConfig
    for depth, part in enumerate(parts):
        prefix = ".".join(parts[:depth])
        if prefix in schemas.FREE_FORM:
            return None, part, None
        hints = schemas.field_types(schema)
        if part not in hints:
            known = [f"{prefix}.{k}" if prefix else k for k in hints]
            return None, part, f"{key}: not a setting ({schemas.did_you_mean(key, known)})"
        if depth == len(parts) - 1:
            return schema, part, None
        hint = hints[part]
        if depth == 0 and part in schemas.GROUP_SCHEMAS:
            options = schemas.GROUP_SCHEMAS[part]
            explicit = [n for n in choices.get(part, []) if n in options]
            names = explicit or list(options)  # else the option comes from the defaults or a preset
            setting = parts[1]
            holders = [n for n in names if setting in schemas.field_types(options[n])]
            lacking = [n for n in names if n not in holders]
            if not holders or (explicit and lacking):
                known = sorted({f"{part}.{k}" for n in lacking for k in schemas.field_types(options[n])})
                which = f"{part}={','.join(lacking)}" if explicit else f"any {part}"
                return None, setting, f"{key}: not a setting of {which} ({schemas.did_you_mean(key, known)})"
            types = {schemas.field_types(options[n])[setting] for n in holders}
            if len(parts) > 2 or len(types) > 1:
                return None, setting, None  # nested, or typed differently by the options: Hydra checks
            schema = options[holders[0]]
            continue
        if not isinstance(hint, type) or not hasattr(hint, "__dataclass_fields__"):
            return None, part, None  # below a leaf or a mapping: Hydra says what is wrong
        schema = hint
    return None, parts[-1], None


def _check_setting(override: Override, choices: dict[str, list[str]]) -> str | None:
    """A key no schema has, or a value its field's type refuses, as one line."""
    key = override.key_or_group
    schema, name, error = _schema_field(key, choices)
    if error or schema is None or override.is_delete():
        return error
    value = override.value()
    items = value.list if isinstance(value, ChoiceSweep) else [value]
    node = OmegaConf.structured(schema)
    for item in items:
        if not isinstance(item, bool | int | float | str | list) or (isinstance(item, str) and "${" in item):
            continue  # range(), interval(), null, interpolations: Hydra's to check
        try:
            node[name] = item
        except OmegaConfBaseException as err:
            reason = str(err).splitlines()[0]
            if isinstance(item, float) and item.is_integer():
                reason += f": write {key}={int(item)}"
            text = override.input_line.split("=", 1)[1] if len(items) == 1 else _show(item)
            return f"{key}={text}: {reason}"
        # a range or a device, each value of a sweep (a resume's changes included)
        if message := number_problem(key, node[name]) or (key == "device" and device_problem(str(item))):
            return message
    return None


def _show(value: Any) -> str:
    return str(value).replace(" ", "") if isinstance(value, list) else str(value)


def normalize_overrides(argv: Sequence[str]) -> list[str]:
    """``argv`` with each integral float given to an integer setting written as that integer
    (``train.total_steps=1e6`` -> ``train.total_steps=1000000``): the typed config would refuse the float."""
    out = []
    for arg in argv:
        override = _parse(arg)
        value = override.value() if override is not None and not override.is_sweep_override() else None
        if isinstance(value, float) and value.is_integer():
            schema, name, _ = _schema_field(override.key_or_group, {})
            if schema is not None and _is_int(schemas.field_types(schema).get(name)):
                arg = arg[: arg.index("=") + 1] + str(int(value))
        out.append(arg)
    return out


def _is_int(hint: Any) -> bool:
    return hint is int or (int in typing.get_args(hint) and float not in typing.get_args(hint))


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
    """Exits with status 2 and one line for a bad override; otherwise (``argv`` None: ``sys.argv``) passes
    integral floats of integer settings on as integers (:func:`normalize_overrides`)."""
    args = sys.argv[1:] if argv is None else list(argv)
    args = normalize_overrides(args)
    message = check_overrides(args, conf_dir)
    if message:
        print(f"error: {message}", file=sys.stderr)
        sys.exit(2)
    if argv is None:
        sys.argv[1:] = args
