"""ISO 18738-1 motion: travel detection, boundaries and the lift's motion values.

Acceleration and jerk come from the 10 Hz low-passed vertical acceleration (gravity
removed); velocity and distance from integrating it. Travel start and stop are found in
the data: where the low-passed acceleration leaves its rest level by more than the
detection threshold, moved outwards to where it last (first) crossed the rest level.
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
from scipy import integrate, signal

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


def detect_travel(a_lp: np.ndarray, threshold_mps2: float, rest_band_mps2: float
                  ) -> tuple[int, int] | None:
    """Sample indices (start, stop) of the travel in a low-passed acceleration.

    Start (stop) is the last (first) sample before (after) the threshold crossing that is
    back within ``rest_band_mps2`` of the rest level or on its other side.

    Returns None when the acceleration never leaves its rest level (the median) by more
    than ``threshold_mps2``.
    """
    rest = float(np.median(a_lp))
    d = a_lp - rest
    moving = np.flatnonzero(np.abs(d) > threshold_mps2)
    if moving.size == 0:
        return None
    first, last = int(moving[0]), int(moving[-1])
    before = np.flatnonzero(d[:first] * np.sign(d[first]) <= rest_band_mps2)
    start = int(before[-1]) if before.size else 0
    after = np.flatnonzero(d[last + 1:] * np.sign(d[last]) <= rest_band_mps2)
    stop = last + 1 + int(after[0]) if after.size else len(d) - 1
    return start, stop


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
    """
    c = config
    a = np.asarray(az_mps2, dtype=float)
    n = a.size
    a_lp = lowpass(a, fs_hz, c["lowpass_hz"], c["lowpass_order"])
    found = detect_travel(a_lp, c["detection_threshold_mps2"], c["rest_band_mps2"])
    if found is None:
        return None
    i0, i1 = found
    rest = np.ones(n, dtype=bool)
    rest[i0:i1 + 1] = False
    offset = float(a_lp[rest].mean()) if rest.any() else float(np.median(a_lp))
    acc_full = a_lp - offset
    acc = acc_full.copy()
    acc[rest] = 0.0  # at rest by definition: no drift into velocity
    dt = 1.0 / fs_hz
    vel = integrate.cumulative_trapezoid(acc, dx=dt, initial=0.0)
    if i1 > i0:
        ramp = np.clip((np.arange(n) - i0) / (i1 - i0), 0.0, 1.0)
        vel = vel - vel[i1] * ramp
    vel[i1:] = 0.0
    dist = integrate.cumulative_trapezoid(vel, dx=dt, initial=0.0)
    i_vmax = int(np.argmax(np.abs(vel)))
    direction = 1 if vel[i_vmax] >= 0 else -1
    travel = abs(float(dist[i1]))
    if travel < c["min_travel_m"]:
        return None
    acc_dir = direction * acc
    s_dir = direction * dist
    jerk = np.gradient(direction * acc_full, dt)  # unclipped: no step at the boundaries
    speed = direction * vel
    vmax = float(speed[i_vmax])

    cruise = np.flatnonzero(speed >= c["constant_velocity_fraction"] * vmax)
    cv0, cv1 = int(cruise[0]), int(cruise[-1])
    accel = acc_dir[i0:cv0 + 1]
    decel = -acc_dir[cv1:i1 + 1]
    ca0, ca1 = _region(accel, c["constant_acceleration_fraction"])
    cd0, cd1 = _region(decel, c["constant_acceleration_fraction"])
    ca0, ca1, cd0, cd1 = ca0 + i0, ca1 + i0, cd0 + cv1, cd1 + cv1

    margin = c["start_margin_s"]
    r0 = max(0, i0 - round(margin * fs_hz))
    r1 = min(n - 1, i1 + round(margin * fs_hz))
    t = t0_s + np.arange(n) * dt
    dm = c["distance_margin_m"]
    if travel > 2 * dm:
        inner0 = t[int(np.argmax(s_dir >= dm))]
        inner1 = t[int(np.flatnonzero(s_dir <= travel - dm)[-1])]
    else:
        inner0 = inner1 = None
    bounds = Boundaries(
        travel_start_s=t[i0], travel_stop_s=t[i1], ride_start_s=t[r0], ride_stop_s=t[r1],
        inner_start_s=inner0, inner_stop_s=inner1,
        constant_acceleration_start_s=t[ca0], constant_acceleration_stop_s=t[ca1],
        constant_velocity_start_s=t[cv0], constant_velocity_stop_s=t[cv1],
        constant_deceleration_start_s=t[cd0], constant_deceleration_stop_s=t[cd1])
    motion = Motion(
        direction=direction,
        max_acceleration_mps2=float(accel.max()),
        max_deceleration_mps2=float(decel.max()),
        a95_acceleration_mps2=a95(acc_dir[ca0:ca1 + 1]),
        a95_deceleration_mps2=a95(-acc_dir[cd0:cd1 + 1]),
        max_jerk_mps3=float(np.abs(jerk[r0:r1 + 1]).max()),
        max_velocity_mps=vmax,
        v95_mps=a95(speed[cv0:cv1 + 1]),
        travel_distance_m=travel,
        travel_time_s=(i1 - i0) * dt)
    return MotionAnalysis(motion, bounds, acc_dir, direction * speed, dist, jerk)


def _region(values: np.ndarray, fraction: float) -> tuple[int, int]:
    """First and last index where ``values`` reach ``fraction`` of their maximum."""
    hits = np.flatnonzero(values >= fraction * values.max())
    return int(hits[0]), int(hits[-1])
