"""A recording as the gap diagnosis reads it: the twin's inputs and the cabin IMU it
predicts, aligned on one regular sample clock.

Sources are the project's MCAP recordings (the tower streams of one car, aligned as
:func:`twin.record.csv_io.aligned_columns` does) and the CSV interchange format of
docs/architecture.md. Plain numpy; the MCAP reading is :mod:`twin.record`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin import interchange
from twin.errors import InputError
from twin.gap.settings import load_settings

IMU = interchange.IMU_COLUMNS
REQUIRED = ("f1", "f2", *(f"cabin_{c}" for c in IMU), *(f"sledge_{c}" for c in IMU))
AXES = IMU  # the cabin IMU's channels, as the diagnosis names them


@dataclass
class GapData:
    """``n`` aligned samples of one car.

    ``cabin`` and ``sledge`` are the IMUs' specific force (m/s^2) and rate (rad/s) in
    sensor axes, ``forces_N`` the actuator forces f1, f2, ``travel`` the travel position
    s (m), speed v (m/s) and acceleration a (m/s^2) of frame O.
    """

    t_s: np.ndarray
    fs_hz: float
    cabin: np.ndarray
    sledge: np.ndarray
    forces_N: np.ndarray
    travel: np.ndarray
    source: str = "<memory>"
    car: str | None = None
    filled: np.ndarray | None = None  # (n,) bool: samples put back into short gaps

    def __post_init__(self) -> None:
        if self.filled is None:
            self.filled = np.zeros(len(self.t_s), dtype=bool)

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def duration_s(self) -> float:
        return len(self.t_s) / self.fs_hz

    def slice(self, start: int, stop: int) -> GapData:
        sl = slice(start, stop)
        return GapData(self.t_s[sl], self.fs_hz, self.cabin[sl], self.sledge[sl],
                       self.forces_N[sl], self.travel[sl], self.source, self.car,
                       self.filled[sl])


def from_columns(columns: dict[str, np.ndarray], source: str, car: str | None = None,
                 max_gap_s: float | None = None) -> GapData:
    """GapData from interchange columns; travel columns may be missing (a car at rest),
    the acceleration is then the speed's derivative. Gaps of up to ``max_gap_s``
    (default ``[analysis] max_fill_gap_s``: dropped batches) are filled and marked."""
    missing = [c for c in ("t", *REQUIRED) if c not in columns]
    if missing:
        raise InputError(f"{source}: the gap diagnosis needs column(s) "
                         f"{', '.join(missing)} (the twin's inputs and the cabin IMU)")
    if max_gap_s is None:
        max_gap_s = load_settings()["analysis"]["max_fill_gap_s"]
    regular = interchange.fill_short_gaps(columns, source, max_gap_s)
    columns = regular.columns
    t = np.asarray(columns["t"], float)
    fs = interchange.sampling_rate(t, source)
    n = len(t)
    zeros = np.zeros(n)
    s = np.asarray(columns.get("s", zeros), float)
    v = np.asarray(columns.get("v", zeros), float)
    a = np.asarray(columns["a"], float) if "a" in columns else np.gradient(v, 1 / fs)

    def block(prefix):
        return np.column_stack([np.asarray(columns[f"{prefix}_{c}"], float) for c in IMU])

    data = GapData(t, fs, block("cabin"), block("sledge"),
                   np.column_stack([columns["f1"], columns["f2"]]).astype(float),
                   np.column_stack([s, v, a]), source, car, regular.filled)
    for name in ("cabin", "sledge", "forces_N", "travel"):
        if not np.isfinite(getattr(data, name)).all():
            raise InputError(f"{source}: non-finite values in {name}")
    return data


def read_gap_data(path: str | Path, car: str | None = None) -> GapData:
    """A recording by path: ``.mcap`` (this project's recorder) or CSV interchange."""
    path = Path(path)
    if not path.exists():
        raise InputError(f"{path}: no such file")
    if path.suffix.lower() == ".mcap":
        from twin.record.csv_io import aligned_columns
        aligned = aligned_columns(path, car)
        return from_columns(aligned.columns, str(path), aligned.car)
    return from_columns(interchange.read_csv(path).columns, str(path), car)
