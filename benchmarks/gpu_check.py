"""GPU check: train.py's env steps per second and step-time breakdown at the paper's PointMaze (MEGA) and
FetchStack2 (OMEGA) settings on ``cuda``, in under 5 minutes.

    python benchmarks/gpu_check.py [--steps-pointmaze 3000] [--steps-stack2 5000] [--device cuda] \
        [-- more train.py overrides]

Each setting is ``benchmarks/step_breakdown.py``'s measurement (2,500 warm-up steps, then the measured
steps) with the preset's networks, batch and optimisation cadence. Prints a markdown table for
docs/RESULTS.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from step_breakdown import format_table, run_breakdown  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--steps-pointmaze", type=int, default=3000)
    parser.add_argument("--steps-stack2", type=int, default=5000)
    parser.add_argument("--device", default="cuda")
    parser.add_argument("--timeout", type=float, default=140.0, help="seconds per setting")
    parser.add_argument("--warmup", type=int, default=2500)
    parser.add_argument("--interval", type=int, default=500)
    parser.add_argument("overrides", nargs="*", help="more train.py overrides for both settings (after --)")
    args = parser.parse_args()
    if args.device.startswith("cuda"):
        if not torch.cuda.is_available():
            sys.exit("error: no CUDA device is visible: run this on a GPU machine (or pass --device cpu)")
        print(f"device: {torch.cuda.get_device_name()}, torch {torch.__version__}")
    settings = {
        "PointMaze, MEGA": ("paper_pointmaze", args.steps_pointmaze, ["selector=mega"]),
        "FetchStack2, OMEGA": ("paper_fetch_stack2", args.steps_stack2, ["selector=omega"]),
    }
    results = {}
    for name, (preset, steps, overrides) in settings.items():
        results[name] = run_breakdown(
            preset,
            steps,
            warmup=args.warmup,
            interval=args.interval,
            device=args.device,
            overrides=[*overrides, *args.overrides],
            timeout=args.timeout,
        )
        print(f"{name}: {results[name]['steps_per_s']:.1f} env steps/s ({results[name]['wall_s']:.0f} s)")
    print(format_table(results))


if __name__ == "__main__":
    main()
