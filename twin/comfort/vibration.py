"""ISO 18738-1 vibration: peak-to-peak values of a weighted acceleration and their A95.

The weighted signal is cut at its zero crossings into half-cycles; the peak of each
half-cycle is its largest magnitude; a peak-to-peak value is the sum of the magnitudes of
two adjacent peaks (overlapping pairs: n peaks give n - 1 values). Only half-cycles that
are complete (a zero crossing on both sides) and lie inside the evaluation window count.

A sampled peak is lower than the true one (at 256 Hz, a 63 Hz sine loses up to 29 %),
so each peak is refined between samples with a windowed-sinc (band-limited)
interpolator: a parabola through the three samples gives a first offset, the sinc
interpolant is evaluated around it and a parabola through those values gives the peak.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_CHUNK = 32768


def a95(values) -> float:
    """The A95 of a set of values (ISO 18738-1): the value that 95 % do not exceed.

    Index rule: sort the n values ascending, ``v[0] <= ... <= v[n-1]``; A95 is ``v[k]``
    with ``k = n - 1 - floor(5 n / 100)`` (0-based), the smallest index such that at
    least 95 % of the values are <= ``v[k]``. This is the same value as the paper's
    wording "the highest value after the largest five percent are ignored" (drop
    ``floor(0.05 n)`` largest values, take the maximum of the rest): both give
    ``n - 1 - floor(0.05 n)``. No interpolation between values (unlike
    ``numpy.percentile``): A95 is always one of the measured values.

    Parameters
    ----------
    values : array_like
        At least one value.

    Returns
    -------
    float
        NaN for an empty input.
    """
    v = np.asarray(values, dtype=float).ravel()
    n = v.size
    if n == 0:
        return float("nan")
    k = n - 1 - (5 * n) // 100
    return float(np.partition(v, k)[k])


@dataclass(frozen=True)
class Peaks:
    """Half-cycle peaks of a signal.

    Attributes
    ----------
    index : ndarray of float
        Position of each peak in samples (fractional after interpolation).
    value : ndarray of float
        Signed peak value (its sign is that of the half-cycle).
    """

    index: np.ndarray
    value: np.ndarray


def half_cycle_peaks(x, start: int = 0, stop: int | None = None, interpolate: bool = True,
                     half_taps: int = 16, kaiser_beta: float = 8.0) -> Peaks:
    """Peaks of the complete half-cycles of ``x`` lying within samples [start, stop).

    Parameters
    ----------
    x : array_like, shape (n,)
        Weighted acceleration; zero counts as positive.
    start, stop : int
        Evaluation window in samples; samples outside it still serve the interpolator.
    interpolate : bool
        Refine each peak between samples (band-limited); else the largest sample.
    half_taps, kaiser_beta : int, float
        Windowed-sinc interpolator: taps each side and Kaiser window beta.

    Returns
    -------
    Peaks
    """
    x = np.asarray(x, dtype=float)
    stop = len(x) if stop is None else min(stop, len(x))
    start = max(0, start)
    seg = x[start:stop]
    if seg.size < 3:
        return Peaks(np.zeros(0), np.zeros(0))
    positive = seg >= 0
    edges = np.flatnonzero(positive[1:] != positive[:-1]) + 1
    if edges.size < 2:
        return Peaks(np.zeros(0), np.zeros(0))
    # complete half-cycles: [edges[i], edges[i+1])
    starts = edges[:-1]
    mag = np.abs(seg)
    seg_max = np.maximum.reduceat(mag[: edges[-1]], starts)
    k = _first_argmax(mag, edges, seg_max) + start
    if not interpolate:
        return Peaks(k.astype(float), x[k])
    idx, val = _refine(x, k, half_taps, kaiser_beta)
    return Peaks(idx, val)


def _first_argmax(mag: np.ndarray, edges: np.ndarray, seg_max: np.ndarray) -> np.ndarray:
    """Index of the first sample reaching ``seg_max`` in each half-cycle [edges[i], edges[i+1]).

    One comparison over the signal; ties (rare) are resolved on the short list of hits,
    not with a per-sample owner array.
    """
    inside = mag[edges[0]:edges[-1]]
    hits = np.flatnonzero(inside == np.repeat(seg_max, np.diff(edges))) + edges[0]
    owner = np.searchsorted(edges, hits, side="right")
    first = np.ones(hits.size, dtype=bool)
    first[1:] = owner[1:] != owner[:-1]
    return hits[first]


def _refine(x: np.ndarray, k: np.ndarray, half_taps: int, beta: float):
    """Band-limited refinement of the peaks at integer samples ``k`` of ``x``.

    Peaks closer than ``half_taps`` to either end of ``x`` lack the context for the
    sinc interpolator and get the three-sample parabola only.
    """
    n = len(x)
    xm = x[np.clip(k - 1, 0, n - 1)]
    x0 = x[k]
    xp = x[np.clip(k + 1, 0, n - 1)]
    u0 = _parabola_vertex(xm, x0, xp)
    out_idx = k + u0
    out_val = x0 - 0.25 * (xm - xp) * u0
    inner = np.flatnonzero((k >= half_taps) & (k < n - half_taps))
    table = _kernel_table(half_taps, beta)
    taps = np.arange(-half_taps + 1, half_taps + 1)
    h = 0.125
    for lo in range(0, inner.size, _CHUNK):
        sel = inner[lo:lo + _CHUNK]
        kk = k[sel]
        win = x[kk[:, None] + taps[None, :]]
        uu = u0[sel]
        vm = _sinc_eval(win, uu - h, table)
        v0 = _sinc_eval(win, uu, table)
        vp = _sinc_eval(win, uu + h, table)
        du = _parabola_vertex(vm, v0, vp)
        v1 = v0 - 0.25 * (vm - vp) * du
        out_idx[sel] = kk + uu + du * h
        out_val[sel] = v1
    # refinement never lowers a peak below its largest sample
    lower = np.abs(out_val) < np.abs(x0)
    out_val[lower] = x0[lower]
    return out_idx, out_val


_TABLE_STEPS = 2048  # kernel rows per sample of offset


def _kernel_table(half_taps: int, beta: float) -> np.ndarray:
    """Windowed-sinc weights for offsets -1.5 .. 1.5 samples in 1/_TABLE_STEPS steps."""
    key = (half_taps, beta)
    if key not in _TABLES:
        u = np.arange(-1.5 * _TABLE_STEPS, 1.5 * _TABLE_STEPS + 1) / _TABLE_STEPS
        taps = np.arange(-half_taps + 1, half_taps + 1)
        d = u[:, None] - taps[None, :]
        w = np.i0(beta * np.sqrt(np.clip(1 - (d / half_taps) ** 2, 0, None))) / np.i0(beta)
        _TABLES[key] = np.sinc(d) * w
    return _TABLES[key]


_TABLES: dict = {}


def _parabola_vertex(ym, y0, yp):
    """Offset (in steps, within +-0.5) of the vertex of the parabola through 3 points."""
    denom = ym - 2 * y0 + yp
    with np.errstate(divide="ignore", invalid="ignore"):
        u = 0.5 * (ym - yp) / denom
    return np.clip(np.nan_to_num(u, nan=0.0, posinf=0.0, neginf=0.0), -0.5, 0.5)


def _sinc_eval(win, u, table):
    """Interpolant at offset u (per row, |u| <= 1.5) from the samples ``win``."""
    rows = np.rint((u + 1.5) * _TABLE_STEPS).astype(np.intp)
    return np.einsum("ij,ij->i", win, table[rows])


def peak_to_peak(peaks) -> np.ndarray:
    """Peak-to-peak values: sums of the magnitudes of adjacent peaks (n peaks -> n-1)."""
    mag = np.abs(np.asarray(peaks, dtype=float))
    return mag[1:] + mag[:-1]


@dataclass(frozen=True)
class VibrationResult:
    """ISO 18738-1 vibration of one axis (m/s^2).

    Attributes
    ----------
    max_pkpk : float
        Largest peak-to-peak value (NaN without any).
    a95_pkpk : float
        A95 of the peak-to-peak values (:func:`a95`).
    n_pkpk : int
        Number of peak-to-peak values.
    t_max_s : float
        Time of the first of the two peaks forming the maximum.
    """

    max_pkpk: float
    a95_pkpk: float
    n_pkpk: int
    t_max_s: float


def vibration(weighted, fs_hz: float, start: int = 0, stop: int | None = None,
              t0_s: float = 0.0, interpolate: bool = True, half_taps: int = 16,
              kaiser_beta: float = 8.0) -> VibrationResult:
    """Max and A95 peak-to-peak of a weighted signal within samples [start, stop).

    Parameters
    ----------
    weighted : array_like
        Weighted acceleration (m/s^2), e.g. from :func:`twin.comfort.weighting.weight`.
    fs_hz : float
        Sampling rate.
    start, stop : int
        Evaluation window in samples (ISO 18738-1 boundaries).
    t0_s : float
        Time of sample 0, for ``t_max_s``.

    Returns
    -------
    VibrationResult
    """
    peaks = half_cycle_peaks(weighted, start, stop, interpolate, half_taps, kaiser_beta)
    pkpk = peak_to_peak(peaks.value)
    if pkpk.size == 0:
        return VibrationResult(float("nan"), float("nan"), 0, float("nan"))
    i = int(np.argmax(pkpk))
    return VibrationResult(float(pkpk[i]), a95(pkpk), int(pkpk.size),
                           t0_s + float(peaks.index[i]) / fs_hz)
