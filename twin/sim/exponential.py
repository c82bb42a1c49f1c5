"""A one-evaluation-per-step integrator for the twin: exact linear part, explicit rest.

The car vibrates about its static equilibrium with angles of 1e-4 rad, so the
nonlinear model (eq. 3) is its linearization (eq. 5) plus a remainder that is about
1e-4 of it. Write the state equation as

    x' = A (x - x_eq) + B (u - u_eq) + r(x, u)

with A, B taken from the nonlinear model at the equilibrium
(:func:`twin.model.linear.state_space`). Over a step with the
inputs held linearly (first-order hold, as :class:`~twin.sim.stepper.Stepper` does with
``sledge_hold="linear"``) the linear part is integrated exactly by the matrix
exponential, and the remainder r, evaluated once at the start of the step from the
full nonlinear model, is held constant:

    x_{k+1} - x_eq = Phi (x_k - x_eq) + G0 (u_k - u_eq) + G1 (u_{k+1} - u_k) + Gr r_k

The same evaluation gives the outputs of eq. (4) at sample k, so a step costs one
evaluation where RK4 needs four. The error comes only from r's change over a step;
``twin bench model`` measures it against the adaptive reference.
"""

from __future__ import annotations

import numpy as np
from numba import njit
from scipy import linalg

from twin.errors import InputError
from twin.model.car import CarModel
from twin.model.linear import TWIN_INPUTS, state_space
from twin.model.multibody import evaluate
from twin.model.vec import JIT
from twin.sim.stepper import Stepper


def discretize(A: np.ndarray, B: np.ndarray, h: float):
    """Phi, G0, G1, Gr of a first-order hold over a step of h (block matrix exponential).

    With u(t) = u_k + (t/h)(u_{k+1} - u_k): G0 = int_0^h e^{A s} ds B and
    G1 = int_0^h e^{A (h - t)} (t / h) dt B; Gr = int_0^h e^{A s} ds.
    """
    n, m = B.shape
    Bx = np.hstack([B, np.eye(n)])  # the remainder enters like an input with B = I
    mm = m + n
    big = np.zeros((n + 2 * mm, n + 2 * mm))
    big[:n, :n] = A * h
    big[:n, n:n + mm] = Bx * h
    big[n:n + mm, n + mm:] = np.eye(mm)
    E = linalg.expm(big)
    Phi = E[:n, :n]
    G0x = E[:n, n:n + mm]
    G1x = E[:n, n + mm:]
    return tuple(np.ascontiguousarray(a) for a in (Phi, G0x[:, :m], G1x[:, :m], G0x[:, m:]))


@njit(**JIT)
def exponential_run(x, Useq, P, J, G, Bw, M, rhs, qdd, xdot, Y, x_eq, U_eq, cols, D,
                    xdot_valid):
    """Advance ``x`` over ``len(Useq) - 1`` steps; ``Y[k]`` gets the outputs at sample k+1.

    With r_k = x'_k - A dx_k - B du_k folded in: dx_{k+1} = (Phi - Gr A) dx_k + Gr x'_k
    + (G0 - Gr B) du_k + G1 (u_{k+1} - u_k); ``D`` = [Phi - Gr A, Gr, G0 - Gr B, G1]
    side by side (one argument: each array argument costs a call its unboxing). With
    ``xdot_valid`` the caller vouches that ``xdot`` holds x' at (x, Useq[0]).
    """
    nx = x.shape[0]
    m = cols.shape[0]
    nsteps = Useq.shape[0] - 1
    dx = np.empty(nx)
    du0 = np.empty(m)
    du1 = np.empty(m)
    ydummy = np.empty(Y.shape[1])
    if not xdot_valid:
        evaluate(False, x, Useq[0], P, J, G, Bw, M, rhs, qdd, xdot, ydummy, False, False)
    for s in range(nsteps):
        for i in range(nx):
            dx[i] = x[i] - x_eq[i]
        for j in range(m):
            du0[j] = Useq[s, cols[j]] - U_eq[cols[j]]
            du1[j] = Useq[s + 1, cols[j]] - Useq[s, cols[j]]
        for i in range(nx):
            acc = x_eq[i]
            for k in range(nx):
                acc += D[i, k] * dx[k] + D[i, nx + k] * xdot[k]
            for j in range(m):
                acc += D[i, 2 * nx + j] * du0[j] + D[i, 2 * nx + m + j] * du1[j]
            x[i] = acc
        evaluate(False, x, Useq[s + 1], P, J, G, Bw, M, rhs, qdd, xdot, Y[s], True, False)


class ExponentialStepper(Stepper):
    """:class:`~twin.sim.stepper.Stepper` with this integrator, for the 3-DOF twin.

    The linearization is taken once, at the static equilibrium without inputs; the
    inputs are held linearly inside a step (the sledge motion too).
    """

    def __init__(self, model: CarModel, dt_s: float, x0=None, u0=None, t0_s: float = 0.0):
        if model.free:
            raise InputError("the exponential stepper is for the 3-DOF twin variant")
        super().__init__(model, dt_s, x0, u0, t0_s, sledge_hold="linear")
        ss = state_space(model, TWIN_INPUTS)
        self.x_eq, self.U_eq, self.cols = ss.x_eq, ss.U_eq, ss.columns
        self.A, self.B = ss.A, ss.B
        Phi, G0, G1, Gr = discretize(self.A, self.B, self.dt_s)
        self.D = np.ascontiguousarray(np.hstack([Phi - Gr @ self.A, Gr, G0 - Gr @ self.B, G1]))

    def _run(self, useq: np.ndarray, Y: np.ndarray, XX: np.ndarray | None = None) -> None:
        if XX is not None:
            raise InputError("the exponential stepper does not return states")
        ws = self.model.ws
        exponential_run(self.x, useq, self.model.P, ws.J, ws.G, ws.Bw, ws.M, ws.rhs, ws.qdd,
                        self._k[0], Y, self.x_eq, self.U_eq, self.cols, self.D,
                        self._derivative_valid)
        self._derivative_valid = True
