"""Linearization of the nonlinear model about its static equilibrium (paper eq. 5, 6).

Everything here is derived from the nonlinear model by central differences of its
compiled right-hand side, never by hand::

    M_lin dq'' = -K_lin dq - D_lin dq' + B_lin u           (eq. 5)

with M_lin = M(q_eq), K_lin = -d(Q - h)/dq, D_lin = -d(Q - h)/dq', B_lin = d(Q - h)/du.
The paper approximates K_lin by diag(c) (eq. 6) and drops the gravity terms;
:attr:`LinearModel.K_gravity` holds exactly what it drops. The outputs (eq. 4) are
linearized the same way into a state-space model (A, B, C, D) for frequency responses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import linalg

from twin.errors import InputError
from twin.model import layout as L
from twin.model.car import CarModel

OUTPUT_POINTS = {
    "P0": (L.Y_A_P0, "kinematic acceleration of P_0, O axes"),
    "Su": (L.Y_A_SU, "kinematic acceleration of S_u, O axes"),
    "cabin_imu": (L.Y_CABIN_F, "cabin IMU specific force, sensor axes"),
    "sledge_imu": (L.Y_SLEDGE_F, "sledge IMU specific force, sensor axes"),
}
INPUTS = {"f1": L.U_F, "f2": L.U_F + 1}


def _central_difference(fun, x0: np.ndarray, steps: np.ndarray) -> np.ndarray:
    """Jacobian d fun / d x by fourth-order central differences (columns per x)."""
    cols = []
    for k, h in enumerate(steps):
        e = np.zeros_like(x0)
        e[k] = h
        f1, f_1 = fun(x0 + e), fun(x0 - e)
        f2, f_2 = fun(x0 + 2 * e), fun(x0 - 2 * e)
        cols.append((8 * (f1 - f_1) - (f2 - f_2)) / (12 * h))
    return np.column_stack(cols)


@dataclass
class Mode:
    f_hz: float
    zeta: float
    f_damped_hz: float
    shape: np.ndarray  # real mode shape over the coordinates, largest entry +1


@dataclass
class LinearModel:
    """The linearized model: second-order (eq. 5) and state-space forms."""

    model: CarModel
    x_eq: np.ndarray
    M: np.ndarray
    K: np.ndarray
    D: np.ndarray
    B: np.ndarray  # (n, 2): generalized forces per newton of f1, f2
    A_ss: np.ndarray
    B_ss: np.ndarray
    C_ss: np.ndarray  # all outputs of layout Y_*
    D_ss: np.ndarray

    @property
    def coordinates(self) -> tuple[str, ...]:
        return self.model.coordinates

    @property
    def K_diag_c(self) -> np.ndarray:
        """The paper's eq. (6) stiffness: diag(c) on the bearing coordinates."""
        K = np.zeros_like(self.K)
        s = self.model.bearing_slice
        K[s, s] = np.diag(self.model.params["bearing.c_Nm_per_rad"])
        return K

    @property
    def K_gravity(self) -> np.ndarray:
        """What eq. (6) drops: K_lin - diag(c) (gravity and geometric terms)."""
        if self.model.free:
            raise InputError("K_gravity is defined for the 3-DOF twin variant")
        return self.K - self.K_diag_c

    def modes(self) -> list[Mode]:
        """Natural frequencies, damping ratios and real mode shapes, lowest first.

        From the eigenvalues lambda of the state matrix: f = |lambda| / 2 pi,
        zeta = -Re(lambda) / |lambda|. The shape is the position part of the eigenvector,
        turned so its largest entry is real, then its real part scaled to +1 there.
        """
        n = self.M.shape[0]
        A2 = np.block([[np.zeros((n, n)), np.eye(n)],
                       [-linalg.solve(self.M, self.K), -linalg.solve(self.M, self.D)]])
        lam, vec = linalg.eig(A2)
        out = []
        for k in np.flatnonzero(lam.imag > 0):
            phi = vec[:n, k]
            j = int(np.argmax(np.abs(phi)))
            phi = phi * np.exp(-1j * np.angle(phi[j]))
            shape = phi.real / phi.real[j]
            out.append(Mode(abs(lam[k]) / (2 * np.pi), -lam[k].real / abs(lam[k]),
                            lam[k].imag / (2 * np.pi), shape))
        return sorted(out, key=lambda m: m.f_hz)

    def frf(self, f_hz, input_name: str = "f1", point: str = "P0") -> np.ndarray:
        """Frequency response from one actuator force to a point's three outputs.

        Returns a complex array (len(f_hz), 3): m/s^2 per N, axes as in
        :data:`OUTPUT_POINTS`.
        """
        if input_name not in INPUTS:
            raise InputError(f"unknown input {input_name!r} (choose from {list(INPUTS)})")
        if point not in OUTPUT_POINTS:
            raise InputError(f"unknown point {point!r} (choose from {list(OUTPUT_POINTS)})")
        j = INPUTS[input_name] - L.U_F
        rows = slice(OUTPUT_POINTS[point][0], OUTPUT_POINTS[point][0] + 3)
        f_hz = np.atleast_1d(np.asarray(f_hz, dtype=float))
        C, Dm = self.C_ss[rows], self.D_ss[rows, j]
        b = self.B_ss[:, j]
        nx = self.A_ss.shape[0]
        out = np.empty((len(f_hz), 3), dtype=complex)
        for k, f in enumerate(f_hz):
            s = 2j * np.pi * f
            out[k] = C @ linalg.solve(s * np.eye(nx) - self.A_ss, b) + Dm
        return out


    def output_second_order(self, point: str = "P0"):
        """Output matrices of a point in second-order form: y = C_q dq + C_qd dq' + C_qdd dq''.

        C_qdd is the point's velocity Jacobian from the model (turned into sensor axes for
        an IMU); C_q and C_qd follow from the state-space outputs, which already hold
        C_qdd times the accelerations: C_ss = [C_q, C_qd] + C_qdd [-M^-1 K, -M^-1 D].
        With them, the response for any stiffness and damping of eq. (5) is
        (C_q + s C_qd + s^2 C_qdd) (s^2 M + s D + K)^-1 B, without linearizing again.
        """
        if point not in OUTPUT_POINTS:
            raise InputError(f"unknown point {point!r} (choose from {list(OUTPUT_POINTS)})")
        n = self.M.shape[0]
        rows = slice(OUTPUT_POINTS[point][0], OUTPUT_POINTS[point][0] + 3)
        C_qdd = self.model.output_acceleration_jacobian(self.x_eq, point)
        MinvK = linalg.solve(self.M, self.K)
        MinvD = linalg.solve(self.M, self.D)
        C_q = self.C_ss[rows, :n] + C_qdd @ MinvK
        C_qd = self.C_ss[rows, n:] + C_qdd @ MinvD
        return C_q, C_qd, C_qdd


def frf_second_order(M, K, D, B, C_q, C_qd, C_qdd, f_hz) -> np.ndarray:
    """(C_q + s C_qd + s^2 C_qdd)(s^2 M + s D + K)^-1 B at s = j 2 pi f, for all f at once.

    Returns a complex array (len(f_hz), outputs, inputs).
    """
    s = 2j * np.pi * np.atleast_1d(np.asarray(f_hz, dtype=float))[:, None, None]
    Z = s * s * M + s * D + K
    Q = np.linalg.solve(Z, np.broadcast_to(B, (len(s), *B.shape)))
    C = C_q + s * C_qd + s * s * C_qdd
    return C @ Q


def linearize(model: CarModel, U0: np.ndarray | None = None,
              x_eq: np.ndarray | None = None) -> LinearModel:
    """Linearize ``model`` about its static equilibrium under gravity and inputs ``U0``
    (default: no force, no travel acceleration, the sledge at rest)."""
    U0 = model.inputs() if U0 is None else U0
    x_eq = model.equilibrium(U0) if x_eq is None else x_eq
    n = model.n
    q0 = x_eq[:n]
    h_q = np.full(n, 1e-6)
    if model.free:
        h_q[:3] = 1e-7  # metres: the guide rollers are stiff
    M = model.mass_matrix(q0, U0)
    K = -_central_difference(lambda q: model.generalized_forces(q, None, U0), q0, h_q)
    D = -_central_difference(lambda qd: model.generalized_forces(q0, qd, U0), np.zeros(n),
                             h_q)
    u_idx = [L.U_F, L.U_F + 1]

    def forces_u(fu):
        U = U0.copy()
        U[u_idx] = fu
        return U

    B = _central_difference(lambda fu: model.generalized_forces(q0, None, forces_u(fu)),
                            U0[u_idx], np.array([1.0, 1.0]))
    K = 0.5 * (K + K.T) if np.allclose(K, K.T, rtol=1e-6, atol=1e-6 * np.abs(K).max()) else K

    def f_x(x):
        return model.evaluate(x, U0)[0]

    def y_x(x):
        return model.evaluate(x, U0)[1]

    hx = np.concatenate([h_q, h_q])
    A_ss = _central_difference(f_x, x_eq, hx)
    C_ss = _central_difference(y_x, x_eq, hx)
    B_ss = _central_difference(lambda fu: model.evaluate(x_eq, forces_u(fu))[0],
                               U0[u_idx], np.array([1.0, 1.0]))
    D_ss = _central_difference(lambda fu: model.evaluate(x_eq, forces_u(fu))[1],
                               U0[u_idx], np.array([1.0, 1.0]))
    return LinearModel(model, x_eq, M, K, D, B, A_ss, B_ss, C_ss, D_ss)
