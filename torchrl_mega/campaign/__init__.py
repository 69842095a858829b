"""Campaigns: a declarative list of ``train.py`` runs that outlives any one session, run through Hydra's
launchers, restartable at any moment, with each run's results copied into the repository.

``python -m torchrl_mega.campaign pointmaze`` runs ``conf/campaign/pointmaze.yaml`` (``--hours H``: only
the runs that end within H hours, checkpointing the others at the limit); ``... status`` prints every run's
state; ``... plot`` draws the campaign's figures from its results folder; ``... table COLUMN ...`` prints
its numbers as a Markdown table.

Example:
    >>> from torchrl_mega.campaign import load_campaign
    >>> campaign = load_campaign("pointmaze")
    >>> campaign.runs[0].name, campaign.runs[0].overrides[-2:]
    ('mega_s0', ('selector=mega', 'seed=0'))
"""

from torchrl_mega.campaign.plots import draw_figure, plot_campaign
from torchrl_mega.campaign.results import ResultsSync, copy_results
from torchrl_mega.campaign.runner import campaign_runner_pid, launcher_overrides, run_campaign
from torchrl_mega.campaign.spec import (
    LOGGED_METRICS,
    Campaign,
    CampaignError,
    Figure,
    Method,
    RunSpec,
    default_results_dir,
    default_runs_dir,
    load_campaign,
)
from torchrl_mega.campaign.state import RunState, campaign_states, format_status, run_state
from torchrl_mega.campaign.table import Column, campaign_table, parse_column
from torchrl_mega.campaign.timelimit import TimeLimit, estimate_seconds, plan_runs

__all__ = [
    "LOGGED_METRICS",
    "Campaign",
    "CampaignError",
    "Column",
    "Figure",
    "Method",
    "ResultsSync",
    "RunSpec",
    "RunState",
    "TimeLimit",
    "campaign_runner_pid",
    "campaign_states",
    "campaign_table",
    "copy_results",
    "default_results_dir",
    "default_runs_dir",
    "draw_figure",
    "estimate_seconds",
    "format_status",
    "launcher_overrides",
    "load_campaign",
    "parse_column",
    "plan_runs",
    "plot_campaign",
    "run_campaign",
    "run_state",
]
