"""A campaign file: the runs (experiment preset x overrides x seeds) in priority order, and its figures.

``conf/campaign/<name>.yaml``::

    name: pointmaze
    experiment: cpu_pointmaze_solve          # +experiment=... of every run (optional)
    overrides: [train.stop_at_success=true]  # every run's overrides
    seeds: [[0], [1, 2]]                     # priority stages: every method's seed 0 first, then 1 and 2
    methods:
      - {name: mega, label: MEGA, overrides: [selector=mega]}
      - {name: minq, label: MinQ, overrides: [selector=minq], priority: 1}  # after every seed of priority 0
    figures:
      - {name: figure3, title: ..., methods: [mega], metrics: [test_success]}

Run ``<method>_s<seed>`` gets ``+experiment=<experiment>``, the campaign's overrides, the method's and
``seed=<seed>``, in that order. Runs go by ``priority`` (a method's, default 0), then by seed stage, then in
the order the methods are listed.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from torchrl_mega.training.setup import CONF_DIR

__all__ = [
    "CAMPAIGN_DIR",
    "Campaign",
    "CampaignError",
    "Figure",
    "Method",
    "RunSpec",
    "default_results_dir",
    "default_runs_dir",
    "load_campaign",
]

CAMPAIGN_DIR = CONF_DIR / "campaign"
REPO_ROOT = CONF_DIR.parent
RUNS_ENV = "TORCHRL_MEGA_CAMPAIGNS"  # where campaigns' run directories go (one folder per campaign)
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")


class CampaignError(ValueError):
    """A bad campaign file, a campaign already being run, or a bad command: a one-line message."""


@dataclass(frozen=True)
class Method:
    """One line of a figure: a name (run names start with it), a legend label and its overrides."""

    name: str
    label: str
    overrides: tuple[str, ...]
    priority: int = 0  # methods of a higher priority run after every seed of the lower ones


@dataclass(frozen=True)
class RunSpec:
    """One run of a campaign: ``<method>_s<seed>`` and the overrides ``train.py`` gets."""

    name: str
    method: Method
    seed: int
    overrides: tuple[str, ...]

    def run_dir(self, runs_dir: str | Path) -> Path:
        """Its run directory under a campaign's ``runs_dir``."""
        return Path(runs_dir) / self.name


@dataclass(frozen=True)
class Figure:
    """A figure ``plot`` draws: one panel per metric, one line per method (mean +- std over its seeds)."""

    name: str
    title: str
    methods: tuple[str, ...]
    metrics: tuple[str, ...]
    x: str = "env_steps"  # or wall_clock (hours, from the logged env_steps_per_s)


@dataclass
class Campaign:
    """A parsed campaign file (see the module docstring); ``runs`` are in priority order."""

    name: str
    path: Path
    runs: list[RunSpec]
    methods: dict[str, Method]
    figures: list[Figure] = field(default_factory=list)

    def run(self, name: str) -> RunSpec:
        for spec in self.runs:
            if spec.name == name:
                return spec
        raise CampaignError(f"campaign {self.name} has no run {name!r}")


def default_runs_dir(name: str) -> Path:
    """``$TORCHRL_MEGA_CAMPAIGNS/<name>``, else ``~/.cache/torchrl-mega/campaigns/<name>``: outside the
    work tree, and not under /tmp, so that a later login on the same machine still has it."""
    root = os.environ.get(RUNS_ENV)
    if root:
        return Path(root).expanduser().resolve() / name
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return (cache / "torchrl-mega" / "campaigns" / name).resolve()


def default_results_dir(name: str) -> Path:
    """``results/<name>`` in the repository: the small artefacts of every run, to be committed."""
    return REPO_ROOT / "results" / name


def _strings(value: Any, where: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if not isinstance(value, list) or not all(isinstance(v, str | int | float) for v in value):
        raise CampaignError(f"{where}: must be a list of overrides such as [selector=mega, seed=0]")
    return tuple(str(v) for v in value)


def load_campaign(name_or_path: str | Path) -> Campaign:
    """Reads ``conf/campaign/<name>.yaml`` (or the YAML file at a path).

    Raises:
        CampaignError: no such campaign, or a malformed file (one line naming the entry).

    Example:
        >>> campaign = load_campaign("pointmaze")
        >>> [run.name for run in campaign.runs[:3]], campaign.runs[0].overrides[0]
        (['mega_s0', 'her_s0', 'omega_s0'], '+experiment=cpu_pointmaze_solve')
    """
    path = Path(name_or_path).expanduser()
    if not (path.suffix in (".yaml", ".yml") and path.is_file()):
        path = CAMPAIGN_DIR / f"{name_or_path}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in CAMPAIGN_DIR.glob("*.yaml"))
        raise CampaignError(
            f"unknown campaign {str(name_or_path)!r}: choose one of {', '.join(known)} ({CAMPAIGN_DIR}) "
            "or give a campaign file's path"
        )
    try:
        raw = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise CampaignError(f"{path}: not valid YAML ({str(err).splitlines()[0]})") from None
    known_keys = {"name", "experiment", "overrides", "seeds", "methods", "figures"}
    if not isinstance(raw, dict) or set(raw) - known_keys:
        extra = sorted(set(raw) - known_keys) if isinstance(raw, dict) else []
        raise CampaignError(f"{path}: unknown entries {extra}; a campaign has {sorted(known_keys)}")
    name = str(raw.get("name") or path.stem)
    base = (f"+experiment={raw['experiment']}",) if raw.get("experiment") else ()
    base += _strings(raw.get("overrides"), f"{path}: overrides")
    stages = raw.get("seeds", [[0]])
    if not isinstance(stages, list) or not all(
        isinstance(stage, list) and all(isinstance(s, int) for s in stage) for stage in stages
    ):
        raise CampaignError(
            f"{path}: seeds must be a list of seed lists in priority order, e.g. [[0], [1, 2]]"
        )
    methods: dict[str, Method] = {}
    for i, entry in enumerate(raw.get("methods") or []):
        if not isinstance(entry, dict) or not _NAME.match(str(entry.get("name", ""))):
            raise CampaignError(f"{path}: methods[{i}] needs a name of letters, digits, '_', '.' or '-'")
        if entry["name"] in methods:
            raise CampaignError(f"{path}: method {entry['name']!r} is listed twice")
        overrides = _strings(entry.get("overrides"), f"{path}: methods[{i}].overrides")
        priority = entry.get("priority", 0)
        if not isinstance(priority, int) or isinstance(priority, bool):
            raise CampaignError(f"{path}: methods[{i}].priority must be an integer (0 first, default 0)")
        label = str(entry.get("label", entry["name"]))
        methods[entry["name"]] = Method(entry["name"], label, overrides, priority)
    if not methods:
        raise CampaignError(f"{path}: no methods")
    runs = [
        RunSpec(f"{m.name}_s{seed}", m, seed, (*base, *m.overrides, f"seed={seed}"))
        for priority in sorted({m.priority for m in methods.values()})
        for stage in stages
        for m in methods.values()
        if m.priority == priority
        for seed in stage
    ]
    if len({r.name for r in runs}) != len(runs):
        raise CampaignError(f"{path}: a seed is listed in two stages")
    figures = []
    for i, entry in enumerate(raw.get("figures") or []):
        missing = [m for m in entry.get("methods", []) if m not in methods]
        if missing or not entry.get("metrics"):
            raise CampaignError(
                f"{path}: figures[{i}] needs metrics and methods of this campaign (not {missing})"
            )
        if entry.get("x", "env_steps") not in ("env_steps", "wall_clock"):
            raise CampaignError(f"{path}: figures[{i}].x must be env_steps or wall_clock")
        figures.append(
            Figure(
                str(entry["name"]),
                str(entry.get("title", entry["name"])),
                tuple(entry["methods"]),
                tuple(entry["metrics"]),
                entry.get("x", "env_steps"),
            )
        )
    return Campaign(name, path, runs, methods, figures)
