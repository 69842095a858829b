"""``python -m torchrl_mega.campaign CAMPAIGN [run | status | plot] [options] [hydra.launcher.<field>=...]``

CAMPAIGN is a name under conf/campaign/ or a campaign file's path. ``run`` (the default) runs every
unfinished run and may be started again at any moment; ``status`` prints each run's state; ``plot`` draws
the figures from the results folder.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

COMMANDS = ("run", "status", "plot")
RUNS_HELP = (
    "run directories (default: $TORCHRL_MEGA_CAMPAIGNS/<name> or ~/.cache/torchrl-mega/campaigns/<name>)"
)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_mega.campaign",
        description="Run a campaign of train.py runs (conf/campaign/), show its status, plot its figures.",
    )
    parser.add_argument("campaign", help="a campaign name (conf/campaign/<name>.yaml) or file")
    parser.add_argument("command", nargs="?", default="run", choices=COMMANDS)
    parser.add_argument("overrides", nargs="*", help="hydra.launcher.<field>=... settings (run only)")
    parser.add_argument("--runs-dir", type=Path, help=RUNS_HELP)
    parser.add_argument("--results-dir", type=Path, help="results copies (default: results/<name>)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="runs at once (joblib)")
    parser.add_argument("--launcher", default="joblib", choices=("joblib", "slurm", "basic"))
    parser.add_argument("--sync-every", type=float, default=60.0, help="seconds between results copies")
    parser.add_argument("--poll", type=float, default=30.0, help="seconds between looks at held runs")
    parser.add_argument(
        "--hours",
        type=float,
        help="run: a time limit; start only runs that end before it, checkpoint every job at it",
    )
    parser.add_argument("--out", type=Path, help="plot: figures folder (default: docs/figures/campaign)")
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    # the command may be left out: `pointmaze hydra.launcher.n_jobs=2` runs
    if len(argv) > 1 and not argv[1].startswith("-") and argv[1] not in COMMANDS:
        argv.insert(1, "run")
    args = _parser().parse_args(argv)
    from torchrl_mega.campaign import (
        CampaignError,
        campaign_runner_pid,
        campaign_states,
        default_results_dir,
        default_runs_dir,
        format_status,
        launcher_overrides,
        load_campaign,
        plot_campaign,
        run_campaign,
    )
    from torchrl_mega.campaign.spec import REPO_ROOT

    try:
        if args.jobs < 1:
            raise CampaignError(f"--jobs={args.jobs}: must be >= 1")
        campaign = load_campaign(args.campaign)
        runs_dir = (args.runs_dir or default_runs_dir(campaign.name)).expanduser().resolve()
        results_dir = (args.results_dir or default_results_dir(campaign.name)).expanduser().resolve()
        if args.command != "run" and args.overrides:
            raise CampaignError(f"{args.overrides[0]}: settings only go with run")
        if args.command == "status":
            states = campaign_states(campaign, runs_dir, results_dir)
            print(format_status(campaign, states, runs_dir, campaign_runner_pid(runs_dir)))
            return 0
        if args.command == "plot":
            out = args.out or REPO_ROOT / "docs" / "figures" / "campaign"
            for path in plot_campaign(campaign, results_dir, out):
                print(path)
            return 0
        launcher = launcher_overrides(args.launcher, args.jobs, args.overrides)
        return run_campaign(
            campaign,
            runs_dir,
            results_dir,
            launcher=launcher,
            sync_every=args.sync_every,
            poll=args.poll,
            hours=args.hours,
        )
    except CampaignError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
