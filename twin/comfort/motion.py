"""ISO 18738-1 motion: travel detection, boundaries and the lift's motion values.

Acceleration and jerk come from the 10 Hz low-passed vertical acceleration (gravity
removed); velocity and distance from integrating it. Travel start and stop are found in
the data. ISO 18738-1 bounds the ride by the car's motion (its start and its stop), so
vibration of a standing car must not read as travel: travel is where the acceleration
low-passed at ``detection_lowpass_hz`` (2 Hz: the acceleration phases stay, car
vibration goes) leaves its rest level by more than the detection threshold; start and
stop are then moved outwards on the 10 Hz signal to where it last (first) crossed the
rest level. On a vibrating car that crossing lies within the vibration's last
half-cycle before the acceleration outgrows it, and never after the 2 Hz signal's
threshold crossing.
The rest level is the mean outside the travel; the velocity left at the stop by the
remaining offset is removed as a linear ramp over the travel (a constant-offset
correction), so the car is at rest after the stop.

Regions (all from the data, fractions in ``config/comfort.toml``):

- acceleration phase: start .. first time the speed reaches ``constant_velocity_fraction``
  of its maximum; deceleration phase: last such time .. stop; constant velocity between.
- constant acceleration (deceleration): where the acceleration in the travel direction is
  at least ``constant_acceleration_fraction`` of its maximum in that phase.
- boundaries: start - start_margin_s, start + distance_margin_m, stop - distance_margin_m,
  stop + start_margin_s.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy import signal

from twin.comfort.vibration import a95


@dataclass(frozen=True)
class Boundaries:
    """Times (s, same clock as the input) of the ISO 18738-1 boundaries and regions."""

    travel_start_s: float
    travel_stop_s: float
    ride_start_s: float
    ride_stop_s: float
    inner_start_s: float | None
    inner_stop_s: float | None
    constant_acceleration_start_s: float
    constant_acceleration_stop_s: float
    constant_velocity_start_s: float
    constant_velocity_stop_s: float
    constant_deceleration_start_s: float
    constant_deceleration_stop_s: float

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Motion:
    """Motion values of one ride (ISO 18738-1), SI units.

    ``direction`` is +1 for up, -1 for down; accelerations are in the travel direction
    (deceleration as a positive number).
    """

    direction: int
    max_acceleration_mps2: float
    max_deceleration_mps2: float
    a95_acceleration_mps2: float
    a95_deceleration_mps2: float
    max_jerk_mps3: float
    max_velocity_mps: float
    v95_mps: float
    travel_distance_m: float
    travel_time_s: float

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class MotionAnalysis:
    """Result of :func:`analyse_motion`: values, boundaries and the derived signals."""

    motion: Motion
    boundaries: Boundaries
    acceleration_mps2: np.ndarray
    velocity_mps: np.ndarray
    distance_m: np.ndarray
    jerk_mps3: np.ndarray


def lowpass(a, fs_hz: float, cutoff_hz: float, order: int) -> np.ndarray:
    """Zero-phase Butterworth low-pass (forward-backward) of ``a``."""
    if cutoff_hz >= fs_hz / 2:
        return np.asarray(a, dtype=float).copy()
    sos = signal.butter(order, cutoff_hz, fs=fs_hz, output="sos")
    return signal.sosfiltfilt(sos, a)


def detect_travel(a_lp: np.ndarray, threshold_mps2: float, rest_band_mps2: float,
                  a_detect: np.ndarray | None = None) -> tuple[int, int] | None:
    """Sample indices (start, stop) of the travel in a low-passed acceleration.

    The travel is where ``a_detect`` (the acceleration low-passed for detection; ``a_lp``
    itself when None) leaves its rest level (the median) by more than
    ``threshold_mps2``. Start (stop) is the last (first) sample of ``a_lp`` before (after)
    that crossing that is back within ``rest_band_mps2`` of the rest level or on its
    other side.

    Returns None when the detection signal never leaves its rest level by more than
    ``threshold_mps2``.
    """
    a_detect = a_lp if a_detect is None else a_detect
    rest = float(np.median(a_detect))
    d_detect = a_detect - rest
    moving = np.abs(d_detect) > threshold_mps2
    first = _first_true(moving)
    if first is None:
        return None
    last = len(moving) - 1 - _first_true(moving[::-1])
    # each end's direction from the detection signal (a vibrating a_lp may be on either
    # side of the rest level there); the search goes out from where a_lp itself crosses
    # the threshold (at the detection crossing or, if the slower signal got there
    # first, the next a_lp crossing), so a clean ride gets the a_lp boundaries
    d = a_lp - rest
    up, down = np.sign(d_detect[first]), np.sign(d_detect[last])
    cross = _first_true(d[first:last + 1] * up > threshold_mps2)
    i = first + (cross if cross is not None else 0)
    cross = _first_true(d[first:last + 1][::-1] * down > threshold_mps2)
    j = last - (cross if cross is not None else 0)
    before = _last_true(d[:i] * up <= rest_band_mps2)
    start = before if before is not None else 0
    after = _first_true(d[j + 1:] * down <= rest_band_mps2)
    stop = j + 1 + after if after is not None else len(d) - 1
    return start, stop


def _first_true(mask: np.ndarray) -> int | None:
    """Index of the first True of ``mask`` (None if there is none), without an index list."""
    if mask.size == 0:
        return None
    i = int(np.argmax(mask))
    return i if mask[i] else None


def _last_true(mask: np.ndarray) -> int | None:
    """Index of the last True of ``mask`` (None if there is none)."""
    i = _first_true(mask[::-1])
    return None if i is None else mask.size - 1 - i


def cumulative_trapezoid(y: np.ndarray, dt: float) -> np.ndarray:
    """Running trapezoidal integral of ``y`` from 0, the same length as ``y``.

    The same arithmetic as ``scipy.integrate.cumulative_trapezoid(y, dx=dt, initial=0)``
    (bit for bit), computed in one output array instead of four temporaries.
    """
    out = np.empty(len(y))
    if out.size:
        out[0] = 0.0
        body = out[1:]
        np.add(y[1:], y[:-1], out=body)
        body *= dt
        body /= 2.0
        np.cumsum(body, out=body)
    return out


def analyse_motion(az_mps2, fs_hz: float, config: dict, t0_s: float = 0.0
                   ) -> MotionAnalysis | None:
    """Motion values and boundaries of one ride from the vertical acceleration.

    Parameters
    ----------
    az_mps2 : array_like
        Vertical acceleration, gravity removed (m/s^2).
    fs_hz : float
        Sampling rate.
    config : dict
        The ``[motion]`` table of ``config/comfort.toml``.
    t0_s : float
        Time of the first sample.

    Returns
    -------
    MotionAnalysis or None
        None when no travel is found (no threshold crossing, or a travel shorter than
        ``min_travel_m``).

    Raises
    ------
    PartialTravel
        When the record starts or ends during the ride (a window cut from a live stream).
    """
    c = config
    a = np.asarray(az_mps2, dtype=float)
    n = a.size
    a_lp = lowpass(a, fs_hz, c["lowpass_hz"], c["lowpass_order"])
    a_detect = lowpass(a_lp, fs_hz, c["detection_lowpass_hz"], c["detection_lowpass_order"])
    found = detect_travel(a_lp, c["detection_threshold_mps2"], c["rest_band_mps2"], a_detect)
    if found is None:
        return None
    i0, i1 = found
    dt = 1.0 / fs_hz
    acc_full = a_lp - _rest_mean(a_lp, i0, i1)
    acc = np.zeros(n)
    acc[i0:i1 + 1] = acc_full[i0:i1 + 1]  # at rest by definition: no drift into velocity
    vel, dist = _integrate_travel(acc, i0, i1, dt)
    travel_slice = slice(i0, i1 + 1)
    i_vmax = i0 + int(np.argmax(np.abs(vel[travel_slice])))
    direction = 1 if vel[i_vmax] >= 0 else -1
    travel = abs(float(dist[i1]))
    if travel < c["min_travel_m"]:
        return None
    acc_dir = acc if direction > 0 else np.negative(acc, out=acc)
    jerk_src = acc_full if direction > 0 else np.negative(acc_full, out=acc_full)
    jerk = np.gradient(jerk_src, dt)  # unclipped: no step at the boundaries
    speed = direction * vel[travel_slice]  # the car is at rest outside the travel
    vmax = float(speed[i_vmax - i0])

    cruise = np.flatnonzero(speed >= c["constant_velocity_fraction"] * vmax) + i0
    cv0, cv1 = int(cruise[0]), int(cruise[-1])
    accel = acc_dir[i0:cv0 + 1]
    decel = -acc_dir[cv1:i1 + 1]
    ca0, ca1 = _region(accel, c["constant_acceleration_fraction"])
    cd0, cd1 = _region(decel, c["constant_acceleration_fraction"])
    ca0, ca1, cd0, cd1 = ca0 + i0, ca1 + i0, cd0 + cv1, cd1 + cv1

    margin = c["start_margin_s"]
    r0 = max(0, i0 - round(margin * fs_hz))
    r1 = min(n - 1, i1 + round(margin * fs_hz))

    def t(i: int) -> float:
        return t0_s + i * dt

    inner = _inner_boundaries(direction * dist, travel, c["distance_margin_m"])
    inner0, inner1 = (None, None) if inner is None else (t(inner[0]), t(inner[1]))
    bounds = Boundaries(
        travel_start_s=t(i0), travel_stop_s=t(i1), ride_start_s=t(r0), ride_stop_s=t(r1),
        inner_start_s=inner0, inner_stop_s=inner1,
        constant_acceleration_start_s=t(ca0), constant_acceleration_stop_s=t(ca1),
        constant_velocity_start_s=t(cv0), constant_velocity_stop_s=t(cv1),
        constant_deceleration_start_s=t(cd0), constant_deceleration_stop_s=t(cd1))
    motion = Motion(
        direction=direction,
        max_acceleration_mps2=float(accel.max()),
        max_deceleration_mps2=float(decel.max()),
        a95_acceleration_mps2=a95(acc_dir[ca0:ca1 + 1]),
        a95_deceleration_mps2=a95(-acc_dir[cd0:cd1 + 1]),
        max_jerk_mps3=float(np.abs(jerk[r0:r1 + 1]).max()),
        max_velocity_mps=vmax,
        v95_mps=a95(speed[cv0 - i0:cv1 - i0 + 1]),
        travel_distance_m=travel,
        travel_time_s=(i1 - i0) * dt)
    return MotionAnalysis(motion, bounds, acc_dir, vel, dist, jerk)


def _rest_mean(a_lp: np.ndarray, i0: int, i1: int) -> float:
    """Mean of ``a_lp`` outside the travel [i0, i1] (the median if there is no outside)."""
    count = a_lp.size - (i1 + 1 - i0)
    if count == 0:
        return float(np.median(a_lp))
    return float((a_lp[:i0].sum() + a_lp[i1 + 1:].sum()) / count)


def _integrate_travel(acc: np.ndarray, i0: int, i1: int, dt: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """Velocity and distance from ``acc`` (zero outside [i0, i1]), full length.

    The velocity left at the stop by the remaining offset is removed as a linear ramp
    over the travel, so the car is at rest from the stop on. Only the travel is
    integrated: before it both are zero, after it the distance stays constant.
    """
    n = acc.size
    lo = max(0, i0 - 1)  # the trapezoid ending at i0 already carries half of acc[i0]
    vel = np.zeros(n)
    seg = vel[lo:i1 + 1]
    seg[:] = cumulative_trapezoid(acc[lo:i1 + 1], dt)
    if i1 > i0:
        seg[i0 - lo:] -= vel[i1] * (np.arange(i1 + 1 - i0) / (i1 - i0))
    vel[i1:] = 0.0
    dist = np.zeros(n)
    dist[lo:i1 + 1] = cumulative_trapezoid(seg, dt)
    dist[i1 + 1:] = dist[i1]
    return vel, dist


def _inner_boundaries(s_dir: np.ndarray, travel: float, margin_m: float
                      ) -> tuple[int, int] | None:
    """First index with distance >= margin and last with <= travel - margin.

    ``s_dir`` is the distance in the travel direction; None when the travel is too short
    for both margins.
    """
    if not travel > 2 * margin_m:
        return None
    return int(np.argmax(s_dir >= margin_m)), _last_true(s_dir <= travel - margin_m)


class PartialTravel(Exception):  # noqa: N818 (a finding, not a failure)
    """The record starts or ends during a ride: no acceleration (or deceleration) phase."""


def _region(values: np.ndarray, fraction: float) -> tuple[int, int]:
    """First and last index where ``values`` reach ``fraction`` of their maximum."""
    if values.size == 0 or not values.max() > 0:
        raise PartialTravel("the record cuts the ride: an acceleration or deceleration "
                            "phase is missing")
    hits = np.flatnonzero(values >= fraction * values.max())
    return int(hits[0]), int(hits[-1])
