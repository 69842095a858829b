"""Command-line checks run before Hydra, so that bad input gets one clear line instead of a traceback."""

from __future__ import annotations

import sys
from collections.abc import Sequence
from pathlib import Path

from torchrl_mega.replay import RFAABRatios
from torchrl_mega.training.checkpoint import MissingCheckpointError, find_checkpoint

GROUPS = ("env", "agent", "selector", "density", "logger")


def _values(raw: str) -> list[str]:
    # Hydra sweeps: a,b,c ; choice(a,b) ; range(...) is only used for numbers
    raw = raw.strip()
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


def exit_on_bad_overrides(conf_dir: str | Path, argv: Sequence[str] | None = None) -> None:
    message = check_overrides(sys.argv[1:] if argv is None else argv, conf_dir)
    if message:
        print(f"error: {message}", file=sys.stderr)
        sys.exit(2)
