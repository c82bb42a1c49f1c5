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


@njit(cache=True, nogil=True)
def first_order_rows(b0, b1, a1, x, z, y):
    """y = (b0 + b1 q^-1) / (1 + a1 q^-1) x down the rows of ``x``, state ``z`` per column
    (transposed direct form II, as scipy.signal.lfilter; a compiled loop because the bus
    delivers blocks of ten samples, where lfilter's call costs more than its work)."""
    for k in range(x.shape[0]):
        for c in range(x.shape[1]):
            out = b0 * x[k, c] + z[c]
            z[c] = b1 * x[k, c] - a1 * out
            y[k, c] = out


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (n, 3) arrays (np.cross costs ten times more on blocks
    of ten samples, which is what the bus delivers)."""
    out = np.empty(a.shape)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


class SledgeMotionEstimator:
    def __init__(self, params: Params, fs_hz: float, f_highpass_hz: float = 0.02,
                 f_leak_hz: float = 1.0):
        self.dt = 1.0 / fs_hz
        self.g = params.g
        self.R_mount = rpy_matrix(params["imu.sledge.mount_rpy_rad"])
        self.r_su = np.asarray(params.points["Cs_to_Su"])
        self.hp = signal.butter(1, f_highpass_hz, "highpass", fs=fs_hz)
        self.integ_angle = self._leaky_integrator(f_highpass_hz)
        self.integ = self._leaky_integrator(f_leak_hz)
        self.reset()

    def _leaky_integrator(self, f_hz: float):
        """y_k = leak y_{k-1} + dt/2 (x_k + x_{k-1}): a trapezoid integrator that forgets
        below ``f_hz``."""
        leak = np.exp(-2 * np.pi * f_hz * self.dt)
        return np.array([self.dt / 2, self.dt / 2]), np.array([1.0, -leak])

    def reset(self) -> None:
        z1 = np.zeros((1, 3))
        self.z = {"w_hp": None, "a_hp": None, "ang": z1.copy(), "vel": z1.copy(),
                  "pos": z1.copy()}
        self.w_past = None  # the last LOOKAHEAD raw rates before the block

    def _run(self, name: str, ba, x: np.ndarray) -> np.ndarray:
        if self.z[name] is None:  # start the high-pass in its steady state on the first block
            self.z[name] = signal.lfilter_zi(*ba)[:, None] * x.mean(axis=0, keepdims=True)
        b, a = ba
        y = np.empty_like(x)
        first_order_rows(b[0], b[1], a[1], np.ascontiguousarray(x), self.z[name][0], y)
        return y

    def estimate(self, sledge_imu: np.ndarray, travel_acc_m_s2: np.ndarray,
                 sledge_imu_ahead: np.ndarray):
        """Sledge coordinates, rates and accelerations (n, 6) each, for one block.

        ``sledge_imu`` (n, 6): specific force (m/s^2) and rate (rad/s) in sensor axes;
        ``sledge_imu_ahead``: the ``LOOKAHEAD`` samples that follow the block.
        """
        f = sledge_imu[:, 0:3] @ self.R_mount.T
        w_raw = sledge_imu[:, 3:6] @ self.R_mount.T
        w_next = sledge_imu_ahead[:, 3:6] @ self.R_mount.T
        if self.w_past is None:
            self.w_past = np.repeat(w_raw[:1], LOOKAHEAD, axis=0)
        span = np.vstack([self.w_past, w_raw, w_next])
        self.w_past = span[-2 * LOOKAHEAD:-LOOKAHEAD].copy()
        n = len(w_raw)
        # the bias is constant, so differentiating the raw rate loses nothing
        wd = sum(c * span[j:j + n] for j, c in enumerate(DIFF_TAPS)) / self.dt
        w = self._run("w_hp", self.hp, w_raw)
        ang = self._run("ang", self.integ_angle, w)
        # specific force to O axes with the estimated tilt: a = R f - g e_z (small angles)
        a_su = f + cross_rows(ang, f)
        a_su[:, 2] -= self.g + travel_acc_m_s2
        a_su = self._run("a_hp", self.hp, a_su)
        r = np.broadcast_to(self.r_su, a_su.shape)
        a_cs = a_su - cross_rows(wd, r) - cross_rows(w, cross_rows(w, r))
        vel = self._run("vel", self.integ, a_cs)
        pos = self._run("pos", self.integ, vel)
        return np.hstack([pos, ang]), np.hstack([vel, w]), np.hstack([a_cs, wd])
