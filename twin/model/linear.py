"""Linearization of the nonlinear model about its static equilibrium (paper eq. 5, 6).

Everything here is derived from the nonlinear model by central differences of its
compiled right-hand side, never by hand::

    M_lin dq'' = -K_lin dq - D_lin dq' + B_lin u           (eq. 5)

with M_lin = M(q_eq), K_lin = -d(Q - h)/dq, D_lin = -d(Q - h)/dq', B_lin = d(Q - h)/du.
The paper approximates K_lin by diag(c) (eq. 6) and drops the gravity terms;
:attr:`LinearModel.K_gravity` holds exactly what it drops. The outputs (eq. 4) are
linearized the same way into a state-space model (A, B, C, D) for frequency responses.

:func:`state_space` is the one first-order linearization (x' = A dx + B du,
y = C dx + D du over any input entries) that the twin's exponential integrator
(:mod:`twin.sim.exponential`), the gap diagnosis' linear twin
(:mod:`twin.gap.linear_twin`) and :func:`linearize` all take, with one set of steps.

For the twin variant the prescribed sledge motion (pose, rate and acceleration, inputs
``U_SQ``, ``U_SQD``, ``U_SQDD``) is an input too, the base excitation of the bearing:
:attr:`LinearModel.B_sledge` holds dQ/dU of the three and :attr:`LinearModel.D_sledge`
the outputs' total direct terms; :meth:`LinearModel.sledge_second_order` puts them in
second-order form.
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
SLEDGE_INPUTS = (L.U_SQ, L.U_SQD, L.U_SQDD)  # 6 each: x, y, z (m), alpha, beta, gamma (rad)
# rows of an output group in the layout and whether it has an acceleration Jacobian
OUTPUT_ROWS = {**{k: (v[0], 3, k) for k, v in OUTPUT_POINTS.items()},
               "sledge_imu6": (L.Y_SLEDGE_F, 6, "sledge_imu"),
               "cabin_imu6": (L.Y_CABIN_F, 6, "cabin_imu")}


# the inputs that move the twin: actuator forces, travel acceleration, sledge motion
TWIN_INPUTS = np.array([L.U_F, L.U_F + 1, L.U_TRAVEL_ACC, *range(L.U_SQ, L.U_SQ + 18)])
FORCE_INPUTS = np.array([L.U_F, L.U_F + 1])
_ACCELERATION_INPUTS = frozenset([L.U_TRAVEL_ACC, *range(L.U_SQDD, L.U_SQDD + 6)])


def state_steps(model: CarModel) -> np.ndarray:
    """Difference steps over the state x = [q, q']: 1e-6 (rad, rad/s), and 1e-7 m and
    m/s for the free variant's sledge translations (its guide rollers are stiff)."""
    h_q = np.full(model.n, 1e-6)
    if model.free:
        h_q[:3] = 1e-7
    return np.concatenate([h_q, h_q])


def input_steps(columns) -> np.ndarray:
    """Difference steps over input entries: 1 N for an actuator force, 1e-4 m/s^2 or
    rad/s^2 for an acceleration (both enter linearly: a large step loses least to
    rounding), 1e-6 m, rad or their rates for the sledge's pose and velocity."""
    return np.array([1.0 if j in (L.U_F, L.U_F + 1)
                     else 1e-4 if j in _ACCELERATION_INPUTS else 1e-6 for j in columns])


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


@dataclass(frozen=True)
class StateSpace:
    """The continuous linear model about a static equilibrium (eq. 5 in first-order
    form, outputs of eq. 4): dx' = A dx + B du, dy = C dx + D du.

    ``du`` are deviations of the input entries ``columns`` from ``U_eq``; ``C`` and ``D``
    hold every output of the layout (``Y_*``).
    """

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    x_eq: np.ndarray
    U_eq: np.ndarray
    columns: np.ndarray


def state_space(model: CarModel, columns=TWIN_INPUTS, U0: np.ndarray | None = None,
                x_eq: np.ndarray | None = None) -> StateSpace:
    """Linearize the state equation and the outputs of ``model`` about its static
    equilibrium under inputs ``U0`` (default: none), over the input entries ``columns``
    (default :data:`TWIN_INPUTS`), by fourth-order central differences of the compiled
    model with the steps of :func:`state_steps` and :func:`input_steps`."""
    U0 = model.inputs() if U0 is None else U0
    x_eq = model.equilibrium(U0) if x_eq is None else x_eq
    columns = np.asarray(columns, dtype=np.int64)
    nx = model.nx

    def stacked(x, U):
        f, y = model.evaluate(x, U)
        return np.concatenate([f, y])

    def with_inputs(v):
        U = U0.copy()
        U[columns] = v
        return U

    AC = _central_difference(lambda x: stacked(x, U0), x_eq, state_steps(model))
    BD = _central_difference(lambda v: stacked(x_eq, with_inputs(v)), U0[columns],
                             input_steps(columns))
    return StateSpace(AC[:nx], BD[:nx], AC[nx:], BD[nx:], x_eq, U0, columns)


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
    # twin variant: inputs U_SQ, U_SQD, U_SQDD side by side (18 columns), else None
    B_sledge: np.ndarray | None = None   # (n, 18): dQ/dU, generalized forces
    D_sledge: np.ndarray | None = None   # (N_Y, 18): total direct terms of the outputs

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


    def sledge_second_order(self, point: str = "cabin_imu"):
        """The prescribed sledge motion as an input in second-order form (eq. 5 with base
        excitation).

        With S the sledge's six coordinates (x, y, z in m, alpha, beta, gamma in rad),

            M dq'' + D dq' + K dq = B u + G_q S + G_qd S' + G_qdd S''
            y = C_q dq + C_qd dq' + C_qdd dq'' + E_q S + E_qd S' + E_qdd S''

        The bearing's springs and dampers act on the coordinates relative to the sledge,
        so G_* hold only the closure, inertia and gravity terms and do not change with c
        and d: the response for any c, d needs no new linearization. E_* are the direct
        terms without the part through dq'' (``D_sledge = E + C_qdd M^-1 G``).

        Parameters
        ----------
        point : str
            A key of :data:`OUTPUT_POINTS`, or "sledge_imu6" / "cabin_imu6" for the six
            readings of an IMU (specific force m/s^2, then angular rate rad/s).

        Returns
        -------
        G : tuple of three (n, 6) arrays
            G_q (N m per m or rad), G_qd (per m/s or rad/s), G_qdd (per m/s^2 or rad/s^2).
        E : tuple of three (rows, 6) arrays
            E_q, E_qd, E_qdd.
        """
        if self.B_sledge is None:
            raise InputError("the sledge motion is an input of the twin variant only")
        if point not in OUTPUT_ROWS:
            raise InputError(f"unknown point {point!r} (choose from {list(OUTPUT_ROWS)})")
        first, size, jac_point = OUTPUT_ROWS[point]
        D = self.D_sledge[first:first + size]
        C_qdd = np.zeros((size, self.M.shape[0]))
        C_qdd[:3] = self.model.output_acceleration_jacobian(self.x_eq, jac_point)
        E = D - C_qdd @ linalg.solve(self.M, self.B_sledge)
        G = tuple(self.B_sledge[:, 6 * k:6 * k + 6] for k in range(3))
        return G, tuple(E[:, 6 * k:6 * k + 6] for k in range(3))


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
    h_q = state_steps(model)[:n]
    M = model.mass_matrix(q0, U0)
    K = -_central_difference(lambda q: model.generalized_forces(q, None, U0), q0, h_q)
    D = -_central_difference(lambda qd: model.generalized_forces(q0, qd, U0), np.zeros(n),
                             h_q)

    def forces_at(columns):
        def forces(v):
            U = U0.copy()
            U[columns] = v
            return model.generalized_forces(q0, None, U)
        return forces

    B = _central_difference(forces_at(FORCE_INPUTS), U0[FORCE_INPUTS],
                            input_steps(FORCE_INPUTS))
    K = 0.5 * (K + K.T) if np.allclose(K, K.T, rtol=1e-6, atol=1e-6 * np.abs(K).max()) else K
    s_idx = np.concatenate([np.arange(o, o + 6) for o in SLEDGE_INPUTS])
    columns = FORCE_INPUTS if model.free else np.concatenate([FORCE_INPUTS, s_idx])
    ss = state_space(model, columns, U0, x_eq)
    nf = len(FORCE_INPUTS)
    B_s = D_s = None
    if not model.free:
        B_s = _central_difference(forces_at(s_idx), U0[s_idx], input_steps(s_idx))
        D_s = ss.D[:, nf:]
    return LinearModel(model, x_eq, M, K, D, B, ss.A, ss.B[:, :nf], ss.C, ss.D[:, :nf],
                       B_s, D_s)
