"""Recordings for identification: CSV interchange files with t, f1, f2 and the cabin IMU,
and the sledge IMU when the recording has it.

The steps are found from the data (:func:`twin.ident.correlation.find_windows`), so no
side file is needed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.errors import InputError
from twin.interchange import Recording, read_csv, sampling_rate

OUTPUT_COLUMNS = ("cabin_ax", "cabin_ay", "cabin_az")
REQUIRED = ("t", "f1", "f2", *OUTPUT_COLUMNS)
SLEDGE_COLUMNS = ("sledge_ax", "sledge_ay", "sledge_az", "sledge_gx", "sledge_gy",
                  "sledge_gz")


@dataclass
class IdentData:
    """Forces and cabin IMU readings of one recording, regularly sampled."""

    f1: np.ndarray
    f2: np.ndarray
    Y: np.ndarray      # (n, 3): cabin_ax, cabin_ay, cabin_az, m/s^2
    fs_hz: float
    source: str
    # (n, 6): sledge IMU specific force m/s^2 and rate rad/s, sensor axes; None if absent
    sledge: np.ndarray | None = field(default=None)


def from_columns(columns: dict, source: str = "<memory>") -> IdentData:
    """Check columns (NaN, length, regular time) and take what identification needs."""
    missing = [c for c in REQUIRED if c not in columns]
    if missing:
        raise InputError(f"{source}: missing column(s) {', '.join(missing)} "
                         f"(identification needs {', '.join(REQUIRED)})")
    have = [c for c in SLEDGE_COLUMNS if c in columns]
    if have and len(have) < len(SLEDGE_COLUMNS):
        raise InputError(f"{source}: sledge IMU column(s) "
                         f"{', '.join(c for c in SLEDGE_COLUMNS if c not in columns)} missing "
                         f"(the sledge IMU needs all of {', '.join(SLEDGE_COLUMNS)})")
    for c in REQUIRED + tuple(have):
        v = np.asarray(columns[c], float)
        bad = ~np.isfinite(v)
        if bad.any():
            raise InputError(f"{source}: column {c!r} is not finite at sample "
                             f"{int(np.flatnonzero(bad)[0])} ({int(bad.sum())} such sample(s))")
    fs = sampling_rate(np.asarray(columns["t"], float), source)
    Y = np.column_stack([np.asarray(columns[c], float) for c in OUTPUT_COLUMNS])
    sledge = (np.column_stack([np.asarray(columns[c], float) for c in SLEDGE_COLUMNS])
              if have else None)
    return IdentData(np.asarray(columns["f1"], float), np.asarray(columns["f2"], float), Y,
                     fs, source, sledge)


def read(path: str | Path) -> IdentData:
    """Read an interchange CSV for identification (errors name the file and the line)."""
    rec: Recording = read_csv(path)
    return from_columns(rec.columns, str(path))
