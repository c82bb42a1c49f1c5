"""Ride profiles: jerk-limited trips of the car along the shaft (frame O's motion)."""

from __future__ import annotations

import numpy as np


def trip_profile(distance_m: float, v_max: float, a_max: float, j_max: float,
                 dt_s: float):
    """A jerk-limited trip (seven phases: jerk, constant acceleration, jerk, cruise, and
    mirrored) from rest to rest over ``distance_m`` (sign: direction).

    Returns ``(s, v, a)`` sampled every ``dt_s`` from the start to the stop.
    v_max and a_max are lowered when the distance is too short to reach them.
    """
    d = abs(distance_m)
    sign = np.sign(distance_m)
    a = min(a_max, np.sqrt(v_max * j_max))
    v = v_max

    def accel_distance(v_, a_):
        # the speed ramp is point-symmetric about its middle: distance = v * t_acc / 2
        tj = a_ / j_max
        ta = max(v_ / a_ - tj, 0.0)
        return v_ * (tj + ta / 2)

    while 2 * accel_distance(v, a) > d:  # too short to reach v: lower it
        v *= 0.98
        a = min(a, np.sqrt(v * j_max))
    tj = a / j_max
    ta = max(v / a - tj, 0.0)
    t_acc = 2 * tj + ta
    t_cruise = (d - 2 * accel_distance(v, a)) / v
    jerk_phases = [(tj, j_max), (ta, 0.0), (tj, -j_max), (t_cruise, 0.0),
                   (tj, -j_max), (ta, 0.0), (tj, j_max)]
    total = 2 * t_acc + t_cruise
    t = np.arange(0.0, total + dt_s / 2, dt_s)
    pos, vel, acc = np.zeros_like(t), np.zeros_like(t), np.zeros_like(t)
    s0 = v0 = a0 = 0.0
    start = 0.0
    for dur, jv in jerk_phases:  # exact polynomials per phase: the trip ends at rest
        sel = (t >= start) & (t <= start + dur)
        tau = t[sel] - start
        acc[sel] = a0 + jv * tau
        vel[sel] = v0 + a0 * tau + jv * tau ** 2 / 2
        pos[sel] = s0 + v0 * tau + a0 * tau ** 2 / 2 + jv * tau ** 3 / 6
        s0, v0, a0 = (s0 + v0 * dur + a0 * dur ** 2 / 2 + jv * dur ** 3 / 6,
                      v0 + a0 * dur + jv * dur ** 2 / 2, a0 + jv * dur)
        start += dur
    return sign * pos, sign * vel, sign * acc


class RidePlan:
    """The car's travel over time: trips at given start times, repeating with a period."""

    def __init__(self, trips, period_s: float, dt_s: float):
        self.period_s = period_s
        self.dt_s = dt_s
        self.trips = []
        start_pos = 0.0
        for start_s, dist, v_max, a_max, j_max in trips:
            s, v, a = trip_profile(dist, v_max, a_max, j_max, dt_s)
            self.trips.append((start_s, start_pos, s, v, a))
            start_pos += s[-1]
        self.net_m = start_pos

    def at(self, t_s: np.ndarray):
        """(s, v, a) at times ``t_s`` (an array)."""
        t_s = np.asarray(t_s, dtype=float)
        cycle = np.floor(t_s / self.period_s)
        tau = t_s - cycle * self.period_s
        v = np.zeros_like(t_s)
        a = np.zeros_like(t_s)
        for start_s, _, _, tv, ta in self.trips:
            k = np.round((tau - start_s) / self.dt_s).astype(int)
            during = (k >= 0) & (k < len(tv))
            v += np.where(during, tv[np.clip(k, 0, len(tv) - 1)], 0.0)
            a += np.where(during, ta[np.clip(k, 0, len(ta) - 1)], 0.0)
        return cycle * self.net_m + self._position(tau), v, a

    def _position(self, tau: np.ndarray) -> np.ndarray:
        pos = np.zeros_like(tau)
        for start_s, start_pos, ts, _, _ in self.trips:
            k = np.round((tau - start_s) / self.dt_s).astype(int)
            before = k < 0
            pos = np.where(before, pos, start_pos + ts[np.clip(k, 0, len(ts) - 1)])
        return pos
