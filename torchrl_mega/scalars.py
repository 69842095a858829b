"""The scalar logs' row format: one ``env_step,value`` line per log row (torchrl's ``CSVLogger``), read by
training (truncating logs on resume), the campaign (a run's last step and speed) and plotting."""

from __future__ import annotations

import csv

__all__ = ["parse_row"]


def parse_row(line: bytes) -> tuple[int, float] | None:
    """``(env_step, value)`` of one line of a scalar log, or ``None`` where it is not such a row.

    Example:
        >>> parse_row(b"5000,0.25\\n"), parse_row(b"5000,0.2\\x00"), parse_row(b"5000")
        ((5000, 0.25), None, None)
    """
    try:
        fields = next(csv.reader([line.decode()]))
        return (int(float(fields[0])), float(fields[1])) if len(fields) == 2 else None
    except (UnicodeDecodeError, ValueError, OverflowError, StopIteration, csv.Error):
        return None
