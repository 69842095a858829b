"""Where train.py's time goes: env steps per second and each phase's share of the wall time.

    python benchmarks/step_breakdown.py --preset paper_pointmaze [--steps 1000] [--device cuda] \
        [--threads 1] [-- more train.py overrides]

Runs ``train.py +experiment=<preset> train.timing=true`` in a temporary directory and reads its CSV logs. The
run first fills the buffer to the paper's 2,500 transitions (``--warmup``; random actions end there too, so
the policy acts during the measurement), then ``--steps`` env steps are measured in intervals of
``--interval`` (the first one is dropped). Phases: env (simulators and collector, selection
excluded), selection (SELECT at episode starts), store (replay writes, normaliser updates), relabel (rfaab
sampling), optimisation (actor and critic steps), density (density refits and the selectors' other models),
logging (metrics, coverage, CSV), other (untimed loop overhead). Evaluation and checkpoints are switched off
during the measurement. On CUDA the device is synchronised at every phase boundary, so each phase is
charged its own kernels.
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PHASES = ("env", "selection", "store", "relabel", "optimisation", "density", "logging", "other")


def run_breakdown(
    preset: str,
    steps: int,
    *,
    warmup: int = 2500,
    interval: int = 500,
    device: str = "cpu",
    threads: int | None = None,
    overrides: list[str] | None = None,
    timeout: float | None = None,
    root: Path | None = None,
) -> dict[str, float]:
    """Runs the measurement; returns ``{"steps_per_s", "ms_per_step", phase: share}`` over the measured
    intervals (weighted by their wall time). ``root``: another checkout whose ``train.py`` (and package) to
    measure, e.g. an older commit for a before / after table."""
    with tempfile.TemporaryDirectory() as tmp:
        run_dir = Path(tmp) / "run"
        args = [
            sys.executable,
            str((root or ROOT) / "train.py"),
            f"+experiment={preset}",
            f"device={device}",
            f"train.total_steps={warmup + steps}",
            f"train.min_buffer={warmup}",
            f"train.random_steps={warmup}",
            f"train.log_every={interval}",
            "train.eval_every=0",
            "train.checkpoint_every=0",
            "train.checkpoint_replay=false",
            "train.timing=true",
            "train.progress=false",
            *([f"torch_threads={threads}"] if threads else []),
            *(overrides or []),
            f"hydra.run.dir={run_dir}",
        ]
        start = time.perf_counter()
        env = None
        if root is not None:  # that checkout's package, not the installed one
            env = {**os.environ, "PYTHONPATH": str(root)}
        proc = subprocess.run(args, capture_output=True, text=True, timeout=timeout, cwd=tmp, env=env)
        if proc.returncode != 0:
            raise RuntimeError(f"train.py failed:\n{proc.stderr[-3000:]}")
        wall = time.perf_counter() - start
        scalars = run_dir / "logs" / "scalars"
        ms = _series(scalars / "time_ms_per_env_step.csv")
        # the first interval after the warm-up is dropped: whole episodes reach the buffer (and optimisation
        # starts) only as they finish, a little after the warm-up's last step
        measured = [s for s in ms if s > warmup + interval]
        if not measured:
            raise RuntimeError("no measured interval: raise --steps (at least 2 x --interval)")
        weights = {s: ms[s] for s in measured}
        total = sum(weights.values())
        out = {"ms_per_step": total / len(measured), "wall_s": wall}
        out["steps_per_s"] = 1000.0 / out["ms_per_step"]
        for phase in PHASES:
            series = _series(scalars / f"time_share_{phase}.csv")
            out[phase] = sum(series.get(s, 0.0) * w for s, w in weights.items()) / total
        return out


def _series(path: Path) -> dict[int, float]:
    if not path.exists():
        return {}
    with open(path) as f:
        return {int(float(row[0])): float(row[1]) for row in csv.reader(f) if row}


def format_table(results: dict[str, dict[str, float]]) -> str:
    """A markdown table: one column per measured setting."""
    names = list(results)
    lines = ["| | " + " | ".join(names) + " |", "|---|" + "---|" * len(names)]
    lines.append("| env steps / s | " + " | ".join(f"{results[n]['steps_per_s']:.1f}" for n in names) + " |")
    lines.append("| ms / env step | " + " | ".join(f"{results[n]['ms_per_step']:.2f}" for n in names) + " |")
    for phase in PHASES:
        lines.append(f"| {phase} | " + " | ".join(f"{100 * results[n][phase]:.1f}%" for n in names) + " |")
    lines.append(
        "| all but optimisation | "
        + " | ".join(f"{100 * (1 - results[n]['optimisation']):.1f}%" for n in names)
        + " |"
    )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--preset", nargs="+", default=["paper_pointmaze"], help="conf/experiment names")
    parser.add_argument("--steps", type=int, default=1000, help="measured env steps (after --warmup)")
    parser.add_argument("--warmup", type=int, default=2500)
    parser.add_argument("--interval", type=int, default=500)
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=None)
    parser.add_argument("overrides", nargs="*", help="more train.py overrides (after --)")
    args = parser.parse_args()
    results = {}
    for preset in args.preset:
        results[preset] = run_breakdown(
            preset,
            args.steps,
            warmup=args.warmup,
            interval=args.interval,
            device=args.device,
            threads=args.threads,
            overrides=args.overrides,
        )
        r = results[preset]
        print(f"{preset}: {r['steps_per_s']:.1f} env steps/s ({r['wall_s']:.0f} s)")
    print(format_table(results))


if __name__ == "__main__":
    main()
