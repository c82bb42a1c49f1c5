"""The CSV interchange format for recordings made elsewhere (docs/architecture.md).

One header row, comma separated, time in seconds in column ``t``, then any of:

============================  ===========================================
column                        meaning (SI)
============================  ===========================================
``s``, ``v``                  travel position (m) and speed (m/s) of frame O
``a``                         travel acceleration of frame O (m/s^2)
``f1``, ``f2``                actuator forces (N)
``i1``, ``i2``                actuator q-currents (A)
``cabin_ax .. cabin_az``      cabin IMU at P0, specific force in sensor axes (m/s^2)
``cabin_gx .. cabin_gz``      cabin IMU angular rate in sensor axes (rad/s)
``sledge_ax .. sledge_gz``    the same six for the sledge IMU at S_u
============================  ===========================================

Columns outside this list are kept (a recording may carry more), and reported by
:func:`unknown_columns`, so a reader can warn about them.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.errors import InputError

IMU_COLUMNS = ("ax", "ay", "az", "gx", "gy", "gz")
KNOWN_COLUMNS = (
    ("t", "s", "v", "a", "f1", "f2", "i1", "i2")
    + tuple(f"cabin_{c}" for c in IMU_COLUMNS)
    + tuple(f"sledge_{c}" for c in IMU_COLUMNS)
)
UNITS = {
    "t": "s", "s": "m", "v": "m/s", "a": "m/s^2", "f1": "N", "f2": "N", "i1": "A", "i2": "A",
    **{f"{b}_{c}": ("m/s^2" if c[0] == "a" else "rad/s") for b in ("cabin", "sledge")
       for c in IMU_COLUMNS},
}


@dataclass
class Recording:
    """Columns of one recording, each a float64 array of the same length."""

    columns: dict[str, np.ndarray]
    source: str = "<memory>"
    meta: dict = field(default_factory=dict)

    @property
    def t(self) -> np.ndarray:
        return self.columns["t"]

    def __getitem__(self, name: str) -> np.ndarray:
        try:
            return self.columns[name]
        except KeyError:
            raise InputError(f"{self.source}: no column {name!r} "
                             f"(has: {', '.join(self.columns)})") from None

    def __contains__(self, name: str) -> bool:
        return name in self.columns

    def __len__(self) -> int:
        return len(self.columns["t"])


def unknown_columns(rec: Recording) -> list[str]:
    """Columns of ``rec`` that the interchange format does not define."""
    return [c for c in rec.columns if c not in KNOWN_COLUMNS]


def read_csv(path: str | Path, min_rows: int = 2) -> Recording:
    """Read an interchange CSV file.

    Raises :class:`InputError` naming the file and the line for: a missing or empty file,
    a header without ``t``, duplicate columns, a non-numeric or NaN cell, a row of the
    wrong length, fewer than ``min_rows`` rows, and time that does not increase.
    """
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not lines:
        raise InputError(f"{path}: empty file")
    header = [h.strip() for h in lines[0].split(",")]
    if "t" not in header:
        raise InputError(f"{path}: line 1: header has no time column 't' "
                         f"(found: {lines[0][:80]!r})")
    dupes = sorted({h for h in header if header.count(h) > 1})
    if dupes:
        raise InputError(f"{path}: line 1: duplicate column(s) {', '.join(dupes)}")
    rows = lines[1:]
    if len(rows) < min_rows:
        raise InputError(f"{path}: {len(rows)} data row(s), need at least {min_rows}")
    try:
        data = np.loadtxt(rows, delimiter=",", dtype=float, ndmin=2)
    except ValueError:
        data = None
    if data is None or data.shape[1] != len(header):
        _raise_bad_row(path, rows, len(header))
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise InputError(f"{path}: line {r + 2}: column {header[c]!r} is {data[r, c]} "
                         f"({int(bad.sum())} non-finite cell(s) in all)")
    columns = {h: np.ascontiguousarray(data[:, k]) for k, h in enumerate(header)}
    rec = Recording(columns, source=str(path))
    check_time_increasing(rec.t, str(path), first_line=2)
    return rec


def _raise_bad_row(path: Path, rows: list[str], ncols: int) -> None:
    for k, row in enumerate(rows):
        cells = row.split(",")
        if len(cells) != ncols:
            raise InputError(f"{path}: line {k + 2}: {len(cells)} cells, header has {ncols}")
        check_number_cells(cells, f"{path}: line {k + 2}")
    raise InputError(f"{path}: cannot parse as CSV")


def check_number_cells(cells, where: str) -> None:
    """An InputError at ``where`` (file and line) naming the first cell that is not a
    number."""
    for cell in cells:
        try:
            float(cell)
        except ValueError:
            raise InputError(f"{where}: not a number: {cell.strip()[:40]!r}") from None


def check_time_increasing(t: np.ndarray, where: str, first_line: int = 0) -> None:
    """Raise :class:`InputError` at the first sample where time does not increase."""
    dt = np.diff(t)
    bad = np.flatnonzero(dt <= 0)
    if bad.size:
        k = int(bad[0])
        line = f"line {k + 1 + first_line}" if first_line else f"sample {k + 1}"
        raise InputError(f"{where}: {line}: time does not increase "
                         f"({t[k]:.6g} s then {t[k + 1]:.6g} s; {bad.size} such step(s))")


def sampling_rate(t: np.ndarray, where: str, rtol: float = 1e-3) -> float:
    """The sampling rate of a regularly sampled time vector, in Hz.

    Raises :class:`InputError` if the steps vary by more than ``rtol`` of their median
    and the times leave the regular grid from the first to the last by more than that,
    saying where the worst step is; resampling is the caller's decision, never silent.
    """
    check_time_increasing(t, where)
    dt = np.diff(t)
    median = float(np.median(dt))
    dev = np.abs(dt - median)
    k = int(np.argmax(dev))
    if dev[k] > rtol * median:
        # time printed with few digits (1000.192003 s: 1 us) makes single steps uneven
        # that lie on one regular grid: regular, at the grid's rate
        grid = t[0] + np.arange(len(t)) * (t[-1] - t[0]) / (len(t) - 1)
        if np.max(np.abs(t - grid)) <= rtol * median:
            return (len(t) - 1) / float(t[-1] - t[0])
        raise InputError(
            f"{where}: irregular time: step at sample {k + 1} is {dt[k]:.6g} s, median step "
            f"{median:.6g} s ({int((dev > rtol * median).sum())} irregular step(s)); "
            "resample first")
    return 1.0 / median


@dataclass
class FilledGaps:
    """Samples a recording lost (whole batches dropped on the way) and got back by
    linear interpolation onto its regular grid."""

    columns: dict[str, np.ndarray]  # the columns on the regular grid, ``t`` included
    filled: np.ndarray  # (n,) bool: True where a sample was interpolated

    @property
    def count(self) -> int:
        """The number of gaps filled."""
        return len(true_runs(self.filled)[0])


def true_runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """First index and one past the last of every run of True in a boolean ``mask``."""
    edges = np.diff(np.asarray(mask, bool).astype(np.int8), prepend=0, append=0)
    return np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)


def fill_short_gaps(columns: dict[str, np.ndarray], where: str, max_gap_s: float,
                    rtol: float = 1e-3) -> FilledGaps:
    """Put back the samples of short gaps in a regularly sampled recording.

    A step of ``k`` times the median step (``k >= 2`` within ``rtol``) is ``k - 1``
    missing samples, the way a dropped batch leaves it; gaps of at most ``max_gap_s``
    are filled by linear interpolation of every column and marked in ``filled``, so a
    caller can leave them out of what it scores. Longer gaps and steps that are no
    whole multiple stay as they are, for :func:`sampling_rate` to refuse.
    """
    t = np.asarray(columns["t"], float)
    check_time_increasing(t, where)
    if len(t) < 3:
        return FilledGaps(dict(columns), np.zeros(len(t), dtype=bool))
    dt = np.diff(t)
    median = float(np.median(dt))
    steps = np.rint(dt / median)
    whole = np.abs(dt - steps * median) <= rtol * median * np.maximum(steps, 1)
    gap = whole & (steps >= 2) & ((steps - 1) * median <= max_gap_s + rtol * median)
    if not gap.any():
        return FilledGaps(dict(columns), np.zeros(len(t), dtype=bool))
    index = np.concatenate([[0], np.cumsum(np.where(gap, steps, 1))]).astype(np.int64)
    grid = np.arange(index[-1] + 1)
    filled = np.ones(len(grid), dtype=bool)
    filled[index] = False
    out = {name: np.interp(grid, index, np.asarray(col, float))
           for name, col in columns.items()}
    return FilledGaps(out, filled)


def write_csv(path: str | Path, columns: dict[str, np.ndarray], precision: int = 10) -> Path:
    """Write columns (``t`` first) as an interchange CSV file."""
    path = Path(path)
    if "t" not in columns:
        raise InputError("write_csv: no column 't'")
    names = ["t"] + [c for c in columns if c != "t"]
    n = len(columns["t"])
    for c in names:
        if len(columns[c]) != n:
            raise InputError(f"write_csv: column {c!r} has {len(columns[c])} rows, 't' has {n}")
    data = np.column_stack([np.asarray(columns[c], dtype=float) for c in names])
    path.parent.mkdir(parents=True, exist_ok=True)
    # time with every digit a double has: at 1000 s, 10 digits leave 1 us of a 1 ms step
    fmt = ["%.17g"] + [f"%.{precision}g"] * (len(names) - 1)
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt=fmt)
    return path
