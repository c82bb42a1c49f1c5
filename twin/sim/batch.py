"""Adaptive batch runs of the model, the reference for the fixed-step stepper.

The sampled inputs become the same continuous signal the stepper integrates (first-order
hold; the sledge motion as the piecewise quintic through pose, rate and acceleration,
built here with :class:`scipy.interpolate.BPoly`, independently of the stepper's own
Hermite code), and :func:`scipy.integrate.solve_ivp` integrates it to a tolerance.
"""

from __future__ import annotations

import numpy as np
from scipy import integrate, interpolate

from twin.model import layout as L
from twin.model.car import CarModel


def continuous_input(t: np.ndarray, U: np.ndarray):
    """The function t -> U(t) that the stepper's hold rules describe."""
    sledge = [interpolate.BPoly.from_derivatives(
        t, np.column_stack([U[:, L.U_SQ + j], U[:, L.U_SQD + j], U[:, L.U_SQDD + j]]))
        for j in range(6)]

    def u_of(tq: float) -> np.ndarray:
        k = int(np.clip(np.searchsorted(t, tq, side="right") - 1, 0, len(t) - 2))
        th = (tq - t[k]) / (t[k + 1] - t[k])
        u = U[k] + th * (U[k + 1] - U[k])
        for j, poly in enumerate(sledge):
            u[L.U_SQ + j] = poly(tq)
            u[L.U_SQD + j] = poly(tq, 1)
            u[L.U_SQDD + j] = poly(tq, 2)
        return u

    return u_of


def simulate_adaptive(model: CarModel, t: np.ndarray, U: np.ndarray, x0: np.ndarray,
                      rtol: float = 1e-10, atol: float = 1e-13, method: str = "DOP853"):
    """Integrate from ``x0`` at ``t[0]`` over the sampled inputs ``U`` (rows at ``t``).

    Returns ``(X, Y)``: states and outputs at every sample after the first (rows).
    """
    u_of = continuous_input(t, U)
    ws = model.ws

    def f(tq, x):
        return ws.evaluate(x, u_of(tq), model.P, want_y=False)[0]

    sol = integrate.solve_ivp(f, (t[0], t[-1]), x0, method=method, t_eval=t[1:], rtol=rtol,
                              atol=atol, max_step=float(np.min(np.diff(t))))
    if not sol.success:
        raise RuntimeError(f"adaptive reference failed: {sol.message}")
    X = sol.y.T
    Y = np.array([model.evaluate(X[k], U[k + 1])[1] for k in range(len(X))])
    return X, Y
