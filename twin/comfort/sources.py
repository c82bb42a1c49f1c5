"""Readers for cabin accelerations: interchange CSV, plain t,ax,ay,az CSV, EVA-625 EVIMP1.

Every reader returns a :class:`CabinSignals` in m/s^2 with gravity removed from z and
checks what the analysis relies on: enough samples, finite values, increasing and
regular time. Irregular time is refused unless a resampling rate is given (then the
signals are linearly interpolated onto a regular grid, and the report says so).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin import interchange
from twin.errors import InputError

FORMATS = ("csv", "plain", "evimp1")
UNITS = ("m/s2", "mg", "g")


@dataclass(frozen=True)
class CabinSignals:
    """Three-axis cabin-floor acceleration, gravity removed (m/s^2)."""

    ax: np.ndarray
    ay: np.ndarray
    az: np.ndarray
    fs_hz: float
    t0_s: float
    source: str
    format: str
    resampled: bool = False

    @property
    def n(self) -> int:
        return self.az.size

    @property
    def duration_s(self) -> float:
        return self.n / self.fs_hz


def unit_factor(units: str, gravity_mps2: float, where: str) -> float:
    """Factor from ``units`` ("m/s2", "mg", "g") to m/s^2."""
    factors = {"m/s2": 1.0, "mg": gravity_mps2 / 1000.0, "g": gravity_mps2}
    if units not in factors:
        raise InputError(f"{where}: unknown units {units!r} (use m/s2, mg or g)")
    return factors[units]


def detect_format(path: str | Path) -> str:
    """Guess the format from the first line: EVIMP1, a header with cabin_az, or t,ax,ay,az."""
    path = Path(path)
    try:
        with open(path, errors="replace") as fh:
            first = fh.readline().strip()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    if not first:
        raise InputError(f"{path}: empty file")
    if first == "EVIMP1":
        return "evimp1"
    header = [h.strip() for h in first.split(",")]
    if "cabin_az" in header:
        return "csv"
    if {"t", "ax", "ay", "az"} <= set(header):
        return "plain"
    raise InputError(f"{path}: line 1: unknown format (expected 'EVIMP1', an interchange "
                     f"header with cabin_ax..cabin_az, or t,ax,ay,az; found {first[:60]!r})")


def read_cabin(path: str | Path, config: dict, fmt: str | None = None,
               units: str = "m/s2", remove_gravity: bool = False,
               resample_hz: float | None = None) -> CabinSignals:
    """Read cabin accelerations from any supported file.

    Parameters
    ----------
    path : str or Path
    config : dict
        The ``[input]`` table of ``config/comfort.toml``.
    fmt : {"csv", "plain", "evimp1"}, optional
        Detected from the first line when omitted.
    units : {"m/s2", "mg", "g"}
        Units of a plain CSV file.
    remove_gravity : bool
        Subtract standard gravity from az of a plain CSV file (interchange files always
        carry it and always get it removed; EVIMP1 files never carry it).
    resample_hz : float, optional
        Interpolate irregularly sampled CSV files onto this rate instead of refusing them.
    """
    fmt = fmt or detect_format(path)
    if fmt == "evimp1":
        return read_evimp1(path, config)
    if fmt == "csv":
        return read_interchange(path, config, resample_hz)
    if fmt == "plain":
        return read_plain(path, config, units, remove_gravity, resample_hz)
    raise InputError(f"{path}: unknown format {fmt!r} (use {', '.join(FORMATS)})")


def read_interchange(path, config: dict, resample_hz: float | None = None) -> CabinSignals:
    """Cabin columns of an interchange CSV (IMU specific force: gravity removed from z)."""
    return interchange_cabin(interchange.read_csv(path, min_rows=config["min_samples"]),
                             config, resample_hz)


def interchange_cabin(rec: interchange.Recording, config: dict,
                      resample_hz: float | None = None) -> CabinSignals:
    """Cabin columns of interchange columns in memory (a CSV read, or a recording's
    aligned streams), gravity removed from z as for an interchange file."""
    if len(rec) < config["min_samples"]:
        raise InputError(f"{rec.source}: {len(rec)} sample(s), need at least "
                         f"{config['min_samples']}")
    cols = [rec[c] for c in ("cabin_ax", "cabin_ay", "cabin_az")]
    cols[2] = cols[2] - config["standard_gravity_mps2"]
    return _regular(rec.t, cols, rec.source, "csv", config, resample_hz)


def read_plain(path, config: dict, units: str = "m/s2", remove_gravity: bool = False,
               resample_hz: float | None = None) -> CabinSignals:
    """A plain ``t,ax,ay,az`` CSV in ``units``; gravity removed from az only when asked."""
    factor = unit_factor(units, config["standard_gravity_mps2"], str(path))
    rec = interchange.read_csv(path, min_rows=config["min_samples"])
    cols = [rec[c] * factor for c in ("ax", "ay", "az")]
    if remove_gravity:
        cols[2] = cols[2] - config["standard_gravity_mps2"]
    return _regular(rec.t, cols, str(path), "plain", config, resample_hz)


def read_evimp1(path, config: dict) -> CabinSignals:
    """An EVA-625 raw export: ``EVIMP1``, the sampling rate, rows ``x y z noise``.

    x, y, z are in mg with gravity already removed; the noise column (dBA) is ignored.
    """
    path = Path(path)
    try:
        lines = path.read_text(errors="replace").splitlines()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    if not lines or not lines[0].strip():
        raise InputError(f"{path}: empty file")
    if lines[0].strip() != "EVIMP1":
        raise InputError(f"{path}: line 1: expected 'EVIMP1', found {lines[0].strip()[:40]!r}")
    if len(lines) < 2:
        raise InputError(f"{path}: line 2: missing sampling rate")
    try:
        fs = float(lines[1].strip())
    except ValueError:
        raise InputError(f"{path}: line 2: sampling rate is not a number: "
                         f"{lines[1].strip()[:40]!r}") from None
    if not (np.isfinite(fs) and fs > 0):
        raise InputError(f"{path}: line 2: sampling rate must be positive, got {fs:g}")
    rows = [(k + 3, ln) for k, ln in enumerate(lines[2:]) if ln.strip()]
    if len(rows) < config["min_samples"]:
        raise InputError(f"{path}: {len(rows)} sample row(s), need at least "
                         f"{config['min_samples']}")
    try:
        data = np.loadtxt([ln for _, ln in rows], dtype=float, ndmin=2)
    except ValueError:
        data = None
    if data is None or data.shape[1] < 3:
        _raise_bad_evimp1_row(path, rows)
    bad = ~np.isfinite(data[:, :3])
    if bad.any():
        r, c = np.argwhere(bad)[0]
        raise InputError(f"{path}: line {rows[r][0]}: {'xyz'[c]} is {data[r, c]} "
                         f"({int(bad.sum())} non-finite value(s) in all)")
    mg = config["standard_gravity_mps2"] / 1000.0
    return CabinSignals(data[:, 0] * mg, data[:, 1] * mg, data[:, 2] * mg, fs, 0.0,
                        str(path), "evimp1")


def _raise_bad_evimp1_row(path: Path, rows) -> None:
    width = None
    for line_no, ln in rows:
        cells = ln.split()
        if len(cells) < 3:
            raise InputError(f"{path}: line {line_no}: {len(cells)} value(s), "
                             "expected x y z noise")
        width = width or len(cells)
        if len(cells) != width:
            raise InputError(f"{path}: line {line_no}: {len(cells)} values, earlier rows "
                             f"have {width}")
        interchange.check_number_cells(cells, f"{path}: line {line_no}")
    raise InputError(f"{path}: cannot parse the sample rows")


def _regular(t, cols, where: str, fmt: str, config: dict,
             resample_hz: float | None) -> CabinSignals:
    if resample_hz is None:
        fs = interchange.sampling_rate(t, where, rtol=config["time_step_rtol"])
        return CabinSignals(*cols, fs, float(t[0]), where, fmt)
    if not resample_hz > 0:
        raise InputError(f"{where}: resampling rate must be positive, got {resample_hz:g}")
    interchange.check_time_increasing(t, where)
    grid = t[0] + np.arange(int(np.floor((t[-1] - t[0]) * resample_hz)) + 1) / resample_hz
    if grid.size < config["min_samples"]:
        raise InputError(f"{where}: {grid.size} sample(s) at {resample_hz:g} Hz, need at "
                         f"least {config['min_samples']}")
    out = [np.interp(grid, t, c) for c in cols]
    return CabinSignals(*out, float(resample_hz), float(t[0]), where, fmt, resampled=True)
