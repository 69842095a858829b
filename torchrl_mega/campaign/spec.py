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

import difflib
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from torchrl_mega.plotting.curves import METRIC_LABELS
from torchrl_mega.training.setup import CONF_DIR

__all__ = [
    "CAMPAIGN_DIR",
    "Campaign",
    "CampaignError",
    "Figure",
    "LOGGED_METRICS",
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


# what train.py logs (every selector's metrics() included), for figures: a name not here is a misspelling.
# A scalar train.py starts to log goes here too.
LOGGED_METRICS = frozenset(
    {
        *METRIC_LABELS,
        *("test_success", "test_episodes", "train_success", "intrinsic_success", "intrinsic_success_last10"),
        *("loss_actor", "loss_critic", "q_pred", "q_target", "action_penalty"),
        *("optim_steps", "buffer_size", "desired_goal_coverage", "env_steps_per_s", "time_ms_per_env_step"),
        "torch_threads",
        *("cells_reached", "cell_entropy", "ag_entropy", "density_fits", "density_loss"),
        *("goal_log_density", "goal_q", "candidate_valid_fraction", "all_invalid_fraction"),
        *("env_goal_fallbacks", "cutoff", "cutoff_floor", "omega_alpha", "omega_kl", "env_goal_fraction"),
        *("goal_disc_loss", "goal_disc_trainings", "goal_disc_prediction", "entropy_gain_score"),
        *("mep_fits", "mep_failed_fits", "mep_converged", "mep_trajectories", "mep_max_priority_ratio"),
    }
)
TIME_SHARE = "time_share_"  # train.timing=true: time_share_<phase>
TOP_KEYS = ("name", "experiment", "overrides", "seeds", "methods", "figures")
METHOD_KEYS = ("name", "label", "overrides", "priority")
FIGURE_KEYS = ("name", "title", "methods", "metrics", "x")
FIGURE_X = ("env_steps", "wall_clock")


def _close(word: str, known: Any) -> str:
    close = difflib.get_close_matches(str(word), [str(k) for k in known], n=1, cutoff=0.6)
    return f"did you mean {close[0]!r}?" if close else f"choose from {', '.join(map(str, known))}"


def _keys(entry: dict[str, Any], known: tuple[str, ...], where: str) -> None:
    for key in entry:
        if key not in known:
            raise CampaignError(
                f"{where}: unknown entry {key!r} ({_close(key, known)}); it has {', '.join(known)}"
            )


def _strings(value: Any, where: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if not isinstance(value, list) or not all(isinstance(v, str | int | float) for v in value):
        raise CampaignError(f"{where}: must be a list of overrides such as [selector=mega, seed=0]")
    return tuple(str(v) for v in value)


def _name(value: Any, where: str) -> str:
    if not isinstance(value, str) or not _NAME.match(value):
        raise CampaignError(f"{where}: needs a name of letters, digits, '_', '.' or '-' (not {value!r})")
    return value


def _list(value: Any, where: str, example: str) -> list[Any]:
    if value is None:
        return []
    if not isinstance(value, list):
        raise CampaignError(f"{where}: must be a list, e.g. {example} (not a {type(value).__name__})")
    return value


def _metric(metric: Any, where: str) -> str:
    if isinstance(metric, str) and (metric in LOGGED_METRICS or metric.startswith(TIME_SHARE)):
        return metric
    raise CampaignError(
        f"{where}: unknown metric {metric!r} ({_close(metric, sorted(LOGGED_METRICS))}); figures draw what "
        "train.py logs (LOGGED_METRICS in torchrl_mega/campaign/spec.py)"
    )


def load_campaign(name_or_path: str | Path) -> Campaign:
    """Reads ``conf/campaign/<name>.yaml`` (or the YAML file at a path).

    Every entry is checked: an unknown key (top level, a method's, a figure's), an unknown metric, a
    misshapen entry or a name that is no plain file name is a one-line error naming it.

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
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as err:
        raise CampaignError(f"{path}: not valid YAML ({str(err).splitlines()[0]})") from None
    except (OSError, UnicodeDecodeError) as err:
        raise CampaignError(f"{path}: cannot be read ({err})") from None
    if not isinstance(raw, dict):
        raise CampaignError(
            f"{path}: a campaign file is a mapping of {', '.join(TOP_KEYS)} (this one is "
            + ("empty)" if raw is None else f"a {type(raw).__name__})")
        )
    _keys(raw, TOP_KEYS, str(path))
    name = _name(raw.get("name", path.stem), f"{path}: name")
    base = (f"+experiment={raw['experiment']}",) if raw.get("experiment") else ()
    base += _strings(raw.get("overrides"), f"{path}: overrides")
    stages = raw.get("seeds", [[0]])
    if (
        not isinstance(stages, list)
        or not stages
        or not all(
            isinstance(stage, list)
            and stage
            and all(isinstance(s, int) and not isinstance(s, bool) for s in stage)
            for stage in stages
        )
    ):
        raise CampaignError(
            f"{path}: seeds must be a list of non-empty seed lists in priority order, e.g. [[0], [1, 2]] "
            f"(not {stages!r})"
        )
    methods: dict[str, Method] = {}
    for i, entry in enumerate(
        _list(raw.get("methods"), f"{path}: methods", "[{name: mega, overrides: [selector=mega]}]")
    ):
        where = f"{path}: methods[{i}]"
        if not isinstance(entry, dict):
            raise CampaignError(
                f"{where}: must be a mapping such as {{name: mega, overrides: [selector=mega]}}"
            )
        method = _name(entry.get("name"), where)
        _keys(entry, METHOD_KEYS, f"{where} ({method})")
        if method in methods:
            raise CampaignError(f"{path}: method {method!r} is listed twice")
        overrides = _strings(entry.get("overrides"), f"{where}.overrides")
        priority = entry.get("priority", 0)
        if not isinstance(priority, int) or isinstance(priority, bool):
            raise CampaignError(f"{where}.priority must be an integer (0 first, default 0)")
        methods[method] = Method(method, str(entry.get("label", method)), overrides, priority)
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
    figures: list[Figure] = []
    example = "[{name: figure3, methods: [mega], metrics: [test_success]}]"
    for i, entry in enumerate(_list(raw.get("figures"), f"{path}: figures", example)):
        where = f"{path}: figures[{i}]"
        if not isinstance(entry, dict):
            raise CampaignError(f"{where}: must be a mapping such as {example[1:-1]}")
        figure = _name(entry.get("name"), where)
        _keys(entry, FIGURE_KEYS, f"{where} ({figure})")
        if figure in {f.name for f in figures}:
            raise CampaignError(f"{path}: figure {figure!r} is listed twice")
        names = _list(entry.get("methods"), f"{where}.methods", "[mega, her]")
        metrics = _list(entry.get("metrics"), f"{where}.metrics", "[test_success]")
        if not names or not metrics:
            raise CampaignError(f"{where} ({figure}): needs methods and metrics, e.g. {example[1:-1]}")
        for method in names:
            if method not in methods:
                raise CampaignError(
                    f"{where}.methods: {method!r} is no method of this campaign ({_close(method, methods)})"
                )
        x = entry.get("x", "env_steps")
        if x not in FIGURE_X:
            raise CampaignError(f"{where}.x must be env_steps or wall_clock (not {x!r})")
        figures.append(
            Figure(
                figure,
                str(entry.get("title", figure)),
                tuple(names),
                tuple(_metric(m, f"{where}.metrics") for m in metrics),
                x,
            )
        )
    return Campaign(name, path, runs, methods, figures)
