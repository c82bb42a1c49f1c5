"""The model side of the fit: eq. (5) for any c, d, with the measured inputs besides the
active force.

``M_lin q'' + D q' + K q = B_lin u + G(s) S`` with ``K = K_gravity + diag(c)`` and
``D = diag(d)``; the cabin IMU reads ``y = C(s) q + E(s) S`` (C(s) = C_q + s C_qd +
s^2 C_qdd). ``u`` holds both actuator forces: per step the active one (1 N) and the idle
one as measured (its drive answers the neighbour's stroke). ``S`` is the sledge's
6-DOF motion, a base excitation of the bearing, recovered from the sledge IMU through
the twin's own sensor model ``y_sledge = T(s) S``. Every matrix comes from one
linearization of the nonlinear model (:func:`twin.model.linear.linearize`), never
retyped; the bearing's springs act on coordinates relative to the sledge, so G, E and
T do not change with c and d.

A free sledge (one whose motion is measured) does not stand at the twin's zero pose: it
sits on its guide rollers pitched under the car's weight (about 2.6e-4 rad for Table 1),
which turns the bearing's axes and the IMUs' g-terms by as much. ``sledge_free``
linearizes with the sledge at that static pose, the free model's equilibrium (on
MuJoCo-plant recordings the zero pose left c_alpha 0.02 % low and c_gamma 0.01 to
0.03 % high, 2 to 4.5 standard errors).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg

from twin import params as params_mod
from twin.model.car import CarModel
from twin.model.linear import linearize

C_KEY, D_KEY = "bearing.c_Nm_per_rad", "bearing.d_Nms_per_rad"


@dataclass
class Mode:
    f_hz: float
    zeta: float
    shape: np.ndarray


@dataclass
class _Inputs:
    """What :meth:`ResponseModel.drive` reads of a Response."""

    actuator: int
    f_hz: np.ndarray
    idle: np.ndarray | None
    sledge_imu: np.ndarray | None


def _poly(mats, s):
    """mats[0] + s mats[1] + s^2 mats[2] for every s (nf,): (nf, rows, cols)."""
    s = s[:, None, None]
    return mats[0] + s * mats[1] + s * s * mats[2]


class ResponseModel:
    """Eq. (5) for any c, d with the geometry of one linearization (cabin IMU outputs)."""

    def __init__(self, params: params_mod.Params, point: str = "cabin_imu",
                 sledge_free: bool = False):
        model = CarModel(params, "twin")
        U0 = None
        if sledge_free:  # the sledge at its static pose on the guide rollers
            U0 = model.inputs(sledge_q=sledge_static_pose(params))
        lin = linearize(model, U0)
        self.params = params
        self.sledge_free = sledge_free
        self.M, self.K_g, self.B = lin.M, lin.K_gravity, lin.B
        self.C_q, self.C_qd, self.C_qdd = lin.output_second_order(point)
        self.G_s, self.E_s = lin.sledge_second_order(point)
        _, self.T_s = lin.sledge_second_order("sledge_imu6")
        self.c0 = np.asarray(params[C_KEY], float)
        self.d0 = np.asarray(params[D_KEY], float)

    def frf(self, c, d, f_hz, jac: bool = False):
        """H (nf, 3 outputs, 2 inputs) and, with ``jac``, dH/dlog[c, d] (6, nf, 3, 2)."""
        s = 2j * np.pi * np.asarray(f_hz, float)[:, None, None]
        Z = s * s * self.M + s * np.diag(d) + self.K_g + np.diag(c)
        Zi = np.linalg.inv(Z)
        CZi = (self.C_q + s * self.C_qd + s * s * self.C_qdd) @ Zi
        H = CZi @ self.B
        if not jac:
            return H
        Q = Zi @ self.B
        dH = np.empty((6, *H.shape), complex)
        for i in range(3):
            outer = CZi[:, :, i, None] * Q[:, None, i, :]
            dH[i] = -c[i] * outer
            dH[3 + i] = -(s * d[i]) * outer
        return H, dH

    # ---- a measured experiment's inputs ---------------------------------------------
    def sledge_motion(self, f_hz, sledge_imu) -> np.ndarray:
        """The sledge's motion S (nf, 6) from its IMU's phasors (nf, 6): S = T(s)^-1 y."""
        T = _poly(self.T_s, 2j * np.pi * np.asarray(f_hz, float))
        return np.linalg.solve(T, sledge_imu[:, :, None])[:, :, 0]

    def drive(self, r):
        """Generalized force u (nf, 3) and direct output term e (nf, 3) per step of a
        Response, per newton of its active force: B_a + B_idle F_idle + G(s) S, E(s) S."""
        s = 2j * np.pi * np.asarray(r.f_hz, float)
        a = r.actuator - 1
        u = np.broadcast_to(self.B[:, a], (len(s), 3)).astype(complex)
        e = np.zeros((len(s), 3), complex)
        if r.idle is not None:
            u = u + self.B[:, 1 - a] * r.idle[:, None]
        if r.sledge_imu is not None:
            S = self.sledge_motion(r.f_hz, r.sledge_imu)
            u = u + (_poly(self.G_s, s) @ S[:, :, None])[:, :, 0]
            e = (_poly(self.E_s, s) @ S[:, :, None])[:, :, 0]
        return u, e

    def curve(self, c, d, r, f_hz) -> np.ndarray:
        """The predicted response (nf, 3) of experiment ``r`` on any grid ``f_hz``, with its
        measured inputs besides the active force (idle force, sledge IMU) interpolated
        between its steps (and held beyond them): exact at the steps, a smooth guide in
        between, as a Bode plot draws it."""
        f = np.asarray(f_hz, float)

        def interp(v):
            if v is None:
                return None
            m = v.reshape(len(r.f_hz), -1)
            out = np.column_stack([np.interp(f, r.f_hz, m[:, k].real)
                                   + 1j * np.interp(f, r.f_hz, m[:, k].imag)
                                   for k in range(m.shape[1])])
            return out.reshape((len(f), *v.shape[1:]))
        grid = _Inputs(r.actuator, f, interp(r.idle), interp(r.sledge_imu))
        return self.predict(c, d, f, *self.drive(grid))

    def predict(self, c, d, f_hz, u, e, jac: bool = False):
        """y = C(s) Z(s)^-1 u + e (nf, 3) and, with ``jac``, dy/dlog[c, d] (6, nf, 3)."""
        s = 2j * np.pi * np.asarray(f_hz, float)[:, None, None]
        Z = s * s * self.M + s * np.diag(d) + self.K_g + np.diag(c)
        Zi = np.linalg.inv(Z)
        CZi = (self.C_q + s * self.C_qd + s * s * self.C_qdd) @ Zi
        y = (CZi @ u[:, :, None])[:, :, 0] + e
        if not jac:
            return y
        q = (Zi @ u[:, :, None])[:, :, 0]
        dy = np.empty((6, *y.shape), complex)
        for i in range(3):
            outer = CZi[:, :, i] * q[:, i, None]
            dy[i] = -c[i] * outer
            dy[3 + i] = -(s[:, :, 0] * d[i]) * outer
        return y, dy

    def corrected_stderr(self, r, c, d) -> np.ndarray:
        """Standard error (nf, 3) of G - H_idle F_idle - H_s T^-1 y_sledge at c, d.

        From the per-period covariance of [G, F_idle, y_sledge] (``r.cov``): the noise
        of the idle force and of the sledge IMU counts, as the corrections carry it.
        """
        if r.cov is None:
            return r.stderr
        f = np.asarray(r.f_hz, float)
        s = 2j * np.pi * f
        q = r.cov.shape[1]
        V = np.zeros((len(f), 3, q), complex)
        V[:, :, :3] = np.eye(3)
        H = self.frf(c, d, f)
        if r.idle is not None:  # an idle force that is only noise is no input
            V[:, :, 3] = -H[:, :, 1 - (r.actuator - 1)]
        if q > 4:
            Z = _poly((self.K_g + np.diag(c), np.diag(d), self.M), s)
            CZi = _poly((self.C_q, self.C_qd, self.C_qdd), s) @ np.linalg.inv(Z)
            Hs = CZi @ _poly(self.G_s, s) + _poly(self.E_s, s)
            V[:, :, 4:] = -Hs @ np.linalg.inv(_poly(self.T_s, s))
        var = np.einsum("fiq,fqp,fip->fi", V, r.cov, V.conj()).real
        return np.sqrt(np.maximum(var, 0))

    # ---- modes ------------------------------------------------------------------------
    def modes(self, c, d) -> list[Mode]:
        """Natural frequencies and damping ratios of eq. (5), lowest first."""
        K = self.K_g + np.diag(c)
        lam, vec = _eig2(self.M, K, np.diag(d))
        out = []
        for k in np.flatnonzero(lam.imag > 0):
            phi = vec[:3, k]
            j = int(np.argmax(np.abs(phi)))
            shape = (phi * np.exp(-1j * np.angle(phi[j]))).real
            out.append(Mode(abs(lam[k]) / (2 * np.pi), -lam[k].real / abs(lam[k]),
                            shape / shape[j]))
        return sorted(out, key=lambda m: m.f_hz)

    def dominant_channels(self, c, d, actuators) -> list[tuple[int, int]]:
        """For each mode (lowest first): the (actuator, channel) where it dominates most."""
        Mi = linalg.inv(self.M)
        K, D = self.K_g + np.diag(c), np.diag(d)
        lam, V = _eig2(self.M, K, D)
        W = linalg.inv(V)
        B2 = np.vstack([np.zeros((3, 2)), Mi @ self.B])
        Cy = np.hstack([self.C_q - self.C_qdd @ Mi @ K, self.C_qd - self.C_qdd @ Mi @ D])
        R = np.einsum("ok,ka->koa", Cy @ V, W @ B2)        # residues (eig, out, in)
        picks = []
        for k in sorted(np.flatnonzero(lam.imag > 0), key=lambda k: abs(lam[k])):
            w = 1j * lam[k].imag
            contrib = np.abs(R / (w - lam)[:, None, None])
            own = contrib[k]
            dom = own / (contrib.sum(axis=0) - own + 1e-300)
            best = max(((a, o) for a in actuators for o in range(3)),
                       key=lambda ao: dom[ao[1], ao[0] - 1])
            picks.append(best)
        return picks


def sledge_static_pose(params: params_mod.Params) -> np.ndarray:
    """The free sledge's six coordinates (m, rad) at rest under gravity on its guide
    rollers: the 9-DOF model's static equilibrium."""
    return CarModel(params, "free").equilibrium()[:6]


def _eig2(M, K, D):
    n = M.shape[0]
    A2 = np.block([[np.zeros((n, n)), np.eye(n)],
                   [-linalg.solve(M, K), -linalg.solve(M, D)]])
    return linalg.eig(A2)
