"""The twin linearized about its static equilibrium (eq. 5) as a discrete state-space
model over all its inputs, with a generalized torque input at the bearing.

The diagnosis never re-runs the nonlinear twin to try an effect: it adds to the
nonlinear twin's prediction the *change* the effect makes in this linear model,
y_nl + (y_lin,effect - y_lin). The car moves by 1e-4 rad, so what the linearization
leaves out (the remainder of :mod:`twin.sim.exponential`) is about 1e-4 of that change.

The torque input ``tau`` (N m on each Cardan coordinate alpha_b, beta_b, gamma_b, added
to Q of eq. 3) carries the bearing's candidate effects: a changed stiffness or damping
(a linear feedback of the state), a cubic spring, Coulomb friction. Its input matrices
come from the compiled model itself: Q holds -d_j q'_j, so d(x', y)/d(d_j) at a state
with q'_j = v is -v times the response to a unit torque on q_j.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from twin.model import layout as L
from twin.model.car import CarModel
from twin.model.linear import TWIN_INPUTS, state_space
from twin.model.vec import JIT
from twin.sim.exponential import discretize

N_BEARING = 3


@njit(**JIT)
def lti_run(Phi, G0, G1, C, D, du, Y, X):
    """x_{k+1} = Phi x_k + G0 u_k + G1 (u_{k+1} - u_k), y_k = C x_k + D u_k from x_0 = 0
    (first-order hold of the inputs, as the twin's integrator); ``X`` gets the states."""
    n, m = du.shape
    nx = Phi.shape[0]
    ny = C.shape[0]
    x = np.zeros(nx)
    xn = np.empty(nx)
    for k in range(n):
        for i in range(ny):
            acc = 0.0
            for j in range(nx):
                acc += C[i, j] * x[j]
            for j in range(m):
                acc += D[i, j] * du[k, j]
            Y[k, i] = acc
        for j in range(nx):
            X[k, j] = x[j]
        if k + 1 == n:
            break
        for i in range(nx):
            acc = 0.0
            for j in range(nx):
                acc += Phi[i, j] * x[j]
            for j in range(m):
                acc += G0[i, j] * du[k, j] + G1[i, j] * (du[k + 1, j] - du[k, j])
            xn[i] = acc
        for i in range(nx):
            x[i] = xn[i]


@njit(**JIT)
def bearing_delta_run(Phi, Gt, C, Dt, Xb, q_eq, kc, friction_T, friction_w, x0, Y):
    """The change dx, dy a nonlinear bearing torque makes to a run whose states were
    ``Xb`` (deviations from the equilibrium), from dx = ``x0``:
    dx_{k+1} = Phi dx_k + Gt tau_k, dy_k = C dx_k + Dt tau_k, with
    tau_j = -kc_j q_j^3 - T_j tanh(q'_j / w_j) at q = q_eq + Xb_k + dx_k (the cubic on
    the whole angle, as the bearing's spring: its static sag moves too). Three torque
    inputs instead of the twin's 21: the inputs' part is in Xb already. The torque is
    held over a step at its Adams-Bashforth midpoint 1.5 tau_k - 0.5 tau_(k-1): held at
    tau_k it would lag half a step, which for the cubic's stiffness part is a negative
    damping of some per cent of the bearing's."""
    n = Xb.shape[0]
    nx = Phi.shape[0]
    ny = C.shape[0]
    nb = q_eq.shape[0]
    x = x0.copy()
    xn = np.empty(nx)
    tau = np.zeros(nb)
    prev = np.zeros(nb)
    hold = np.zeros(nb)
    for k in range(n):
        for j in range(nb):
            prev[j] = tau[j]
            q = q_eq[j] + Xb[k, j] + x[j]
            t = -kc[j] * q * q * q
            if friction_T[j] != 0.0:
                t -= friction_T[j] * np.tanh((Xb[k, nb + j] + x[nb + j]) / friction_w[j])
            tau[j] = t
            hold[j] = tau[j] if k == 0 else 1.5 * tau[j] - 0.5 * prev[j]
        for i in range(ny):
            acc = 0.0
            for j in range(nx):
                acc += C[i, j] * x[j]
            for j in range(nb):
                acc += Dt[i, j] * tau[j]
            Y[k, i] = acc
        for i in range(nx):
            acc = 0.0
            for j in range(nx):
                acc += Phi[i, j] * x[j]
            for j in range(nb):
                acc += Gt[i, j] * hold[j]
            xn[i] = acc
        for i in range(nx):
            x[i] = xn[i]


@dataclass
class LinearRun:
    Y: np.ndarray  # (n, len(outputs)) output deviations from the equilibrium
    X: np.ndarray  # (n, 6) state deviations: dq (rad), dq' (rad/s)


class LinearTwin:
    """The linearized twin at sample interval ``dt_s`` (FOH, exact for linear inputs).

    ``outputs`` are rows of the model's output layout (``Y_*``); ``A, B, C, D`` the
    continuous model over :data:`~twin.model.linear.TWIN_INPUTS`, ``B_tau, D_tau``
    the torque input's.
    """

    def __init__(self, model: CarModel, dt_s: float, outputs: np.ndarray):
        self.model = model
        self.dt_s = dt_s
        self.outputs = np.asarray(outputs, dtype=np.int64)
        ss = state_space(model, TWIN_INPUTS)
        self.U_eq, self.x_eq, self.cols = ss.U_eq, ss.x_eq, ss.columns
        self.q_eq = self.x_eq[:N_BEARING].copy()
        self.A, self.B = ss.A, ss.B
        self.C, self.D = ss.C[self.outputs], ss.D[self.outputs]
        self.B_tau, self.D_tau = self._torque_input()
        Phi, G0, G1, _ = discretize(self.A, np.hstack([self.B, self.B_tau]), dt_s)
        m = self.B.shape[1]
        self.Phi = Phi
        self.G0, self.G1 = np.ascontiguousarray(G0[:, :m]), np.ascontiguousarray(G1[:, :m])
        self.G_tau = np.ascontiguousarray(G0[:, m:])  # the torque held over a step

    def _torque_input(self):
        P = self.model.P
        v = 1e-3  # rad/s: the damping torque is linear in d, any rate will do
        B_tau, D_tau = [], []
        for j in range(N_BEARING):
            x = self.x_eq.copy()
            x[N_BEARING + j] += v
            d0 = P[L.P_D + j]
            h = 1e-3 * d0
            out = []
            for sign in (1.0, -1.0):
                P[L.P_D + j] = d0 + sign * h
                out.append(self.model.evaluate(x, self.U_eq))
            P[L.P_D + j] = d0
            B_tau.append(-(out[0][0] - out[1][0]) / (2 * h * v))
            D_tau.append(-(out[0][1] - out[1][1])[self.outputs] / (2 * h * v))
        return np.column_stack(B_tau), np.column_stack(D_tau)

    def input_deviation(self, U: np.ndarray) -> np.ndarray:
        """(n, len(TWIN_INPUTS)) inputs minus the equilibrium's, in the model's order."""
        return np.ascontiguousarray(U[:, self.cols] - self.U_eq[self.cols])

    def run(self, du: np.ndarray, columns: np.ndarray | None = None) -> LinearRun:
        """The response to input deviations ``du`` (columns ``columns`` of TWIN_INPUTS
        positions, all when None), from rest at the equilibrium."""
        G0, G1, D = self.G0, self.G1, self.D
        if columns is not None:
            G0, G1, D = (np.ascontiguousarray(a[:, columns]) for a in (G0, G1, D))
        du = np.ascontiguousarray(du, dtype=float)
        Y = np.empty((len(du), len(self.outputs)))
        X = np.empty((len(du), self.model.nx))
        lti_run(self.Phi, G0, G1, self.C, D, du, Y, X)
        return LinearRun(Y, X)

    def run_torque(self, tau: np.ndarray) -> LinearRun:
        """The response to a bearing torque ``tau`` (n, 3) N m, held over each step."""
        tau = np.ascontiguousarray(tau, dtype=float)
        Y = np.empty((len(tau), len(self.outputs)))
        X = np.empty((len(tau), self.model.nx))
        lti_run(self.Phi, self.G_tau, np.zeros_like(self.G_tau), self.C,
                np.ascontiguousarray(self.D_tau), tau, Y, X)
        return LinearRun(Y, X)

    def feedback_change(self, Xb: np.ndarray, K_fb: np.ndarray) -> np.ndarray:
        """The output change (n, outputs) that a linear bearing torque -K_fb x makes to
        a run whose states were ``Xb``: the closed loop (A - B_tau K_fb) driven by the
        torque -K_fb Xb. Linear in ``Xb``, so band-passed states give the band-passed
        change."""
        A = self.A - self.B_tau @ K_fb
        Phi, G0, _, _ = discretize(A, self.B_tau, self.dt_s)
        C = np.ascontiguousarray(self.C - self.D_tau @ K_fb)
        tau = np.ascontiguousarray(-(Xb @ K_fb.T))
        Y = np.empty((len(Xb), len(self.outputs)))
        X = np.empty((len(Xb), self.model.nx))
        lti_run(Phi, np.ascontiguousarray(G0), np.zeros_like(G0), C,
                np.ascontiguousarray(self.D_tau), tau, Y, X)
        return Y

    def bearing_change(self, Xb: np.ndarray, kappa_c, friction_T, friction_w) -> np.ndarray:
        """The output change (n, outputs) of a nonlinear bearing torque (see
        :func:`bearing_delta_run`) to a run whose states were ``Xb``."""
        Y = np.empty((len(Xb), len(self.outputs)))
        w = np.where(np.asarray(friction_w) > 0, friction_w, 1.0).astype(float)
        kappa_c = np.asarray(kappa_c, float)
        bearing_delta_run(self.Phi, self.G_tau, self.C, np.ascontiguousarray(self.D_tau),
                          np.ascontiguousarray(Xb), self.q_eq, kappa_c,
                          np.asarray(friction_T, float), w, self.static_shift(kappa_c), Y)
        return Y

    def static_shift(self, kappa_c: np.ndarray) -> np.ndarray:
        """The state change at rest that a cubic spring -kappa_c q^3 makes (the sag
        under gravity moves), by fixed-point iteration of the linear statics."""
        x0 = np.zeros(self.model.nx)
        nb = N_BEARING
        if not np.any(kappa_c):
            return x0
        A_qq = self.A[nb:, :nb]
        B_q = self.B_tau[nb:, :]
        dq = np.zeros(nb)
        for _ in range(50):
            tau = -kappa_c * (self.q_eq + dq) ** 3
            new = -np.linalg.solve(A_qq, B_q @ tau)
            if np.max(np.abs(new - dq)) < 1e-14:
                dq = new
                break
            dq = new
        x0[:nb] = dq
        return x0
