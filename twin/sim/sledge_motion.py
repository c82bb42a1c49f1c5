"""The sledge's 6-DOF motion from one 6-axis IMU at S_u (it rides on a rigid body).

From the rate gyro: the rotation rates, the angles by integration, the angular
acceleration by differentiation; from the specific force: the acceleration of S_u
(gravity removed with the estimated tilt, the travel acceleration of frame O removed),
moved to C_s with the rigid-body relation a_C = a_S - w' x r - w x (w x r); velocity and
position by integration. The biases (and the static tilt, which an IMU cannot tell from
a bias) are removed by high-passes at ``f_highpass_hz``, started on the first sample so
they need no settling; the angles integrate with a leak at the same frequency, velocity
and position with a strong one at ``f_leak_hz``. The twin needs the sledge's vibration,
not its absolute pose: the bearing springs act on relative angles, and the sledge's
translation enters only through the closed chain's geometry, where a millimetre of
error costs about 0.003 m/s^2 at the cabin floor near resonance. So the position must
never drift, and the strong leak keeps it at the micrometre scale; the velocity it
distorts matters little. These estimates are not exact integrals of each other, so the
twin holds the sledge motion linearly inside a step (``Stepper(sledge_hold="linear")``).

The angular acceleration is the one differentiated signal. A causal differentiator
lags (a backward difference and a low-pass cost about 10 degrees at 11 Hz, and the
frame's resonances amplify that error), and a short smoothed central difference is
0.2 % low at 11 Hz, which near resonance is already as large as the sensor noise. The
7-tap central differentiator of :func:`central_derivative_taps` is exact up to third
order (0.001 % at 11 Hz, no phase error) with the least noise gain such a filter can
have. It needs three samples ahead: the twin runs ``LOOKAHEAD`` samples behind the
newest.
All filters run block by block with their state carried, so any split of a stream
into blocks gives the same numbers.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy import signal

from twin.model.layout import rpy_matrix
from twin.params import Params

LOOKAHEAD = 3


def central_derivative_taps(half_width: int = LOOKAHEAD) -> np.ndarray:
    """Taps c_-m..c_m of the antisymmetric differentiator sum_k c_k x[n+k] / dt that is
    exact for polynomials up to degree 3 and has the least noise gain sum c_k^2.

    With c_k = l1 k + l3 k^3 (the Lagrange solution) the conditions
    2 sum k c_k = 1 and 2 sum k^3 c_k = 0 fix l1 and l3.
    """
    k = np.arange(1, half_width + 1, dtype=float)
    A = 2 * np.array([[np.sum(k ** 2), np.sum(k ** 4)], [np.sum(k ** 4), np.sum(k ** 6)]])
    l1, l3 = np.linalg.solve(A, [1.0, 0.0])
    c = l1 * k + l3 * k ** 3
    return np.concatenate([-c[::-1], [0.0], c])


DIFF_TAPS = central_derivative_taps()  # w[k-3] .. w[k+3]

# rows of the filter state (3 columns each, x y z)
Z_W_HP, Z_ANG, Z_A_HP, Z_VEL, Z_POS = range(5)


@njit(cache=True, nogil=True)
def _first_order(b0, b1, a1, x, z):
    """One sample of y = (b0 + b1 q^-1) / (1 + a1 q^-1) x, state ``z`` (transposed direct
    form II, as scipy.signal.lfilter)."""
    y = b0 * x + z
    return y, b1 * x - a1 * y


@njit(cache=True, nogil=True)
def estimate_rows(imu, travel_acc, ahead, R, r, g, dt, taps, coef, hp_zi, z, w_past,
                  started, q, qd, qdd):
    """The estimate of one block in one compiled pass (a block of ten samples, as the bus
    delivers them, costs numpy's per-call overhead many times over its work).

    ``coef`` rows: (b0, b1, a1) of the high-pass, the angle's and the strong leaky
    integrator; ``z`` (5, 3) the filter states (``Z_*``), ``w_past`` (m, 3) the last raw
    rates before the block, ``started[0]`` whether a block came before (else the
    high-passes start in their steady state on this block's mean, as
    ``hp_zi * mean``, and ``w_past`` holds the first rate). Writes ``q``, ``qd``, ``qdd``.
    """
    n = imu.shape[0]
    m = w_past.shape[0]
    f = np.empty((n, 3))
    span = np.empty((n + 2 * m, 3))
    for k in range(n):
        for i in range(3):
            fs = 0.0
            ws = 0.0
            for j in range(3):
                fs += R[i, j] * imu[k, j]
                ws += R[i, j] * imu[k, 3 + j]
            f[k, i] = fs
            span[m + k, i] = ws
    for k in range(m):
        for i in range(3):
            acc = 0.0
            for j in range(3):
                acc += R[i, j] * ahead[k, 3 + j]
            span[m + n + k, i] = acc
    if not started[0]:
        for k in range(m):
            w_past[k] = span[m]
        for i in range(3):
            mean = 0.0
            for k in range(n):
                mean += span[m + k, i]
            z[Z_W_HP, i] = hp_zi * mean / n
    for k in range(m):
        span[k] = w_past[k]
    hb0, hb1, ha1 = coef[0, 0], coef[0, 1], coef[0, 2]
    ab0, ab1, aa1 = coef[1, 0], coef[1, 1], coef[1, 2]
    ib0, ib1, ia1 = coef[2, 0], coef[2, 1], coef[2, 2]
    w = np.empty(3)
    ang = np.empty(3)
    a_su = np.empty((n, 3))
    for k in range(n):
        for i in range(3):
            w[i], z[Z_W_HP, i] = _first_order(hb0, hb1, ha1, span[m + k, i], z[Z_W_HP, i])
            ang[i], z[Z_ANG, i] = _first_order(ab0, ab1, aa1, w[i], z[Z_ANG, i])
            qd[k, 3 + i] = w[i]
            q[k, 3 + i] = ang[i]
            d = 0.0
            for j in range(2 * m + 1):
                d += taps[j] * span[k + j, i]
            qdd[k, 3 + i] = d / dt
        # specific force to O axes with the estimated tilt: a = R f - g e_z (small angles)
        a_su[k, 0] = f[k, 0] + ang[1] * f[k, 2] - ang[2] * f[k, 1]
        a_su[k, 1] = f[k, 1] + ang[2] * f[k, 0] - ang[0] * f[k, 2]
        a_su[k, 2] = f[k, 2] + ang[0] * f[k, 1] - ang[1] * f[k, 0] - g - travel_acc[k]
    if not started[0]:
        for i in range(3):
            mean = 0.0
            for k in range(n):
                mean += a_su[k, i]
            z[Z_A_HP, i] = hp_zi * mean / n
        started[0] = True
    for k in range(n):
        wx, wy, wz = qd[k, 3], qd[k, 4], qd[k, 5]
        dx, dy, dz = qdd[k, 3], qdd[k, 4], qdd[k, 5]
        # w x r, then w x (w x r) and w' x r: C_s from S_u on the rigid sledge
        cx, cy, cz = wy * r[2] - wz * r[1], wz * r[0] - wx * r[2], wx * r[1] - wy * r[0]
        ccx, ccy, ccz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
        ex, ey, ez = dy * r[2] - dz * r[1], dz * r[0] - dx * r[2], dx * r[1] - dy * r[0]
        rigid = (ex + ccx, ey + ccy, ez + ccz)
        for i in range(3):
            a, z[Z_A_HP, i] = _first_order(hb0, hb1, ha1, a_su[k, i], z[Z_A_HP, i])
            a_cs = a - rigid[i]
            v, z[Z_VEL, i] = _first_order(ib0, ib1, ia1, a_cs, z[Z_VEL, i])
            p, z[Z_POS, i] = _first_order(ib0, ib1, ia1, v, z[Z_POS, i])
            qdd[k, i] = a_cs
            qd[k, i] = v
            q[k, i] = p
    for k in range(m):  # the newest m raw rates before the next block
        w_past[k] = span[n + k]


class SledgeMotionEstimator:
    def __init__(self, params: Params, fs_hz: float, f_highpass_hz: float = 0.02,
                 f_leak_hz: float = 1.0):
        self.dt = 1.0 / fs_hz
        self.g = params.g
        self.R_mount = np.ascontiguousarray(rpy_matrix(params["imu.sledge.mount_rpy_rad"]))
        self.r_su = np.ascontiguousarray(params.points["Cs_to_Su"], dtype=float)
        b, a = signal.butter(1, f_highpass_hz, "highpass", fs=fs_hz)
        self.hp_zi = float(signal.lfilter_zi(b, a)[0])
        self.coef = np.array([[b[0], b[1], a[1]], self._leaky_integrator(f_highpass_hz),
                              self._leaky_integrator(f_leak_hz)])
        self.reset()

    def _leaky_integrator(self, f_hz: float) -> list[float]:
        """(b0, b1, a1) of y_k = leak y_{k-1} + dt/2 (x_k + x_{k-1}): a trapezoid
        integrator that forgets below ``f_hz``."""
        leak = np.exp(-2 * np.pi * f_hz * self.dt)
        return [self.dt / 2, self.dt / 2, -leak]

    def reset(self) -> None:
        self.z = np.zeros((5, 3))
        self.w_past = np.zeros((LOOKAHEAD, 3))  # the last LOOKAHEAD raw rates before the block
        self.started = np.zeros(1, dtype=np.bool_)

    def estimate(self, sledge_imu: np.ndarray, travel_acc_m_s2: np.ndarray,
                 sledge_imu_ahead: np.ndarray):
        """Sledge coordinates, rates and accelerations (n, 6) each, for one block.

        ``sledge_imu`` (n, 6): specific force (m/s^2) and rate (rad/s) in sensor axes;
        ``sledge_imu_ahead``: the ``LOOKAHEAD`` samples that follow the block.
        """
        n = len(sledge_imu)
        q, qd, qdd = np.empty((n, 6)), np.empty((n, 6)), np.empty((n, 6))
        if n == 0:
            return q, qd, qdd
        estimate_rows(np.ascontiguousarray(sledge_imu, dtype=float),
                      np.ascontiguousarray(travel_acc_m_s2, dtype=float),
                      np.ascontiguousarray(sledge_imu_ahead, dtype=float), self.R_mount,
                      self.r_su, self.g, self.dt, DIFF_TAPS, self.coef, self.hp_zi, self.z,
                      self.w_past, self.started, q, qd, qdd)
        return q, qd, qdd
