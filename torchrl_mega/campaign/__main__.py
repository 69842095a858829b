"""``python -m torchrl_mega.campaign CAMPAIGN [run | status | plot | table] [options] [SETTING | COLUMN ...]``

CAMPAIGN is a name under conf/campaign/ or a campaign file's path. ``run`` (the default) runs every
unfinished run and may be started again at any moment; ``status`` prints each run's state; ``plot`` draws
the figures from the results folder; ``table COLUMN ...`` prints the methods' numbers (mean +- std over
the seeds) as a Markdown table (``torchrl_mega.campaign.table``).
"""

from __future__ import annotations

import argparse
import difflib
import os
import signal
import sys
from pathlib import Path

from torchrl_mega.campaign.spec import CampaignError

COMMANDS = ("run", "status", "plot", "table")
RUNS_HELP = (
    "run directories (default: $TORCHRL_MEGA_CAMPAIGNS/<name> or ~/.cache/torchrl-mega/campaigns/<name>)"
)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m torchrl_mega.campaign",
        description="Run a campaign of train.py runs (conf/campaign/), show its status, plot its figures, "
        "tabulate its numbers.",
    )
    parser.add_argument("campaign", help="a campaign name (conf/campaign/<name>.yaml) or file")
    parser.add_argument(
        "rest",
        nargs="*",
        metavar="[run | status | plot | table] [hydra.launcher.<field>=... | COLUMN ...]",
        help="the command (default: run), then hydra.launcher settings (run) or columns (table: "
        "METRIC, METRIC@STEP, METRIC@A-B, end)",
    )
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


def _command(rest: list[str]) -> tuple[str, list[str]]:
    """``(command, overrides)`` from what follows the campaign: the command may be left out."""
    if not rest or "=" in rest[0]:
        return "run", rest
    if rest[0] not in COMMANDS:
        close = difflib.get_close_matches(rest[0], COMMANDS, n=1)
        hint = f"did you mean {close[0]!r}? " if close else ""
        raise CampaignError(f"unknown command {rest[0]!r} ({hint}choose {', '.join(COMMANDS)})")
    return rest[0], rest[1:]


def main(argv: list[str] | None = None) -> int:
    signal.signal(signal.SIGINT, signal.default_int_handler)  # (importing, it was one line and an exit)
    try:
        return _main(argv)
    except KeyboardInterrupt:
        print("stopped (Ctrl-C) before the runner started: nothing was written", file=sys.stderr)
        return 130


def _main(argv: list[str] | None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = _parser().parse_intermixed_args(argv)  # (options anywhere: CAMPAIGN --runs-dir D status)
    from torchrl_mega.campaign import (
        campaign_runner_pid,
        campaign_states,
        campaign_table,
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
        args.command, args.overrides = _command(args.rest)
        if args.jobs < 1:
            raise CampaignError(f"--jobs={args.jobs}: must be >= 1")
        campaign = load_campaign(args.campaign)
        runs_dir = (args.runs_dir or default_runs_dir(campaign.name)).expanduser().resolve()
        results_dir = (args.results_dir or default_results_dir(campaign.name)).expanduser().resolve()
        if args.command != "run" and args.hours is not None:
            raise CampaignError("--hours goes with run")
        if args.command == "table":
            print(campaign_table(campaign, results_dir, args.overrides))
            return 0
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
