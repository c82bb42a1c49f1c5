"""Compiled fixed-step integration of the multibody model over sampled inputs.

Inputs arrive as samples U_k at t_k = t_0 + k h. Between two samples the forces, the
travel acceleration and the rail offsets are linear in time (first-order hold) and the
prescribed sledge motion is the quintic Hermite polynomial through both samples' pose,
rate and acceleration, so the sledge's pose, velocity and acceleration stay consistent
inside a step. :mod:`twin.sim.batch` integrates the same continuous input adaptively.
"""

from __future__ import annotations

from numba import njit

from twin.model import layout as L
from twin.model.multibody import evaluate
from twin.model.vec import JIT


@njit(**JIT)
def hermite5(q0, v0, a0, q1, v1, a1, h, th):
    """Quintic Hermite through (q, q', q'') at both ends of [0, h], at t = th h.

    Returns (q, q', q'') at that point.
    """
    t2 = th * th
    t3 = t2 * th
    t4 = t3 * th
    t5 = t4 * th
    h0 = 1.0 - 10.0 * t3 + 15.0 * t4 - 6.0 * t5
    h1 = th - 6.0 * t3 + 8.0 * t4 - 3.0 * t5
    h2 = 0.5 * t2 - 1.5 * t3 + 1.5 * t4 - 0.5 * t5
    h3 = 0.5 * t3 - t4 + 0.5 * t5
    h4 = -4.0 * t3 + 7.0 * t4 - 3.0 * t5
    h5 = 10.0 * t3 - 15.0 * t4 + 6.0 * t5
    d0 = -30.0 * t2 + 60.0 * t3 - 30.0 * t4
    d1 = 1.0 - 18.0 * t2 + 32.0 * t3 - 15.0 * t4
    d2 = th - 4.5 * t2 + 6.0 * t3 - 2.5 * t4
    d3 = 1.5 * t2 - 4.0 * t3 + 2.5 * t4
    d4 = -12.0 * t2 + 28.0 * t3 - 15.0 * t4
    d5 = 30.0 * t2 - 60.0 * t3 + 30.0 * t4
    s0 = -60.0 * th + 180.0 * t2 - 120.0 * t3
    s1 = -36.0 * th + 96.0 * t2 - 60.0 * t3
    s2 = 1.0 - 9.0 * th + 18.0 * t2 - 10.0 * t3
    s3 = 3.0 * th - 12.0 * t2 + 10.0 * t3
    s4 = -24.0 * th + 84.0 * t2 - 60.0 * t3
    s5 = 60.0 * th - 180.0 * t2 + 120.0 * t3
    hh = h * h
    q = h0 * q0 + h5 * q1 + h * (h1 * v0 + h4 * v1) + hh * (h2 * a0 + h3 * a1)
    v = (d0 * q0 + d5 * q1) / h + d1 * v0 + d4 * v1 + h * (d2 * a0 + d3 * a1)
    a = (s0 * q0 + s5 * q1) / hh + (s1 * v0 + s4 * v1) / h + s2 * a0 + s3 * a1
    return q, v, a


@njit(**JIT)
def interpolate_inputs(U0, U1, th, h, out, hermite):
    """The continuous input at t_k + th h between samples U0 and U1 (see module doc).

    Without ``hermite`` every channel, the sledge's too, is held linearly: for measured
    sledge motion whose pose, rate and acceleration are estimated separately and so are
    not exact integrals of each other, where the quintic would turn their small
    inconsistency into large mid-step accelerations.
    """
    for j in range(L.N_U):
        out[j] = U0[j] + th * (U1[j] - U0[j])
    if not hermite:
        return
    for j in range(6):
        q, v, a = hermite5(U0[L.U_SQ + j], U0[L.U_SQD + j], U0[L.U_SQDD + j],
                           U1[L.U_SQ + j], U1[L.U_SQD + j], U1[L.U_SQDD + j], h, th)
        out[L.U_SQ + j] = q
        out[L.U_SQD + j] = v
        out[L.U_SQDD + j] = a


@njit(**JIT)
def rk4_run(free, x, Useq, h, P, J, G, Bw, M, rhs, qdd, k1, k2, k3, k4, xs, us, ydummy, Y,
            XX, hermite, k1_valid):
    """Advance ``x`` over ``len(Useq) - 1`` steps of size ``h`` (classic Runge-Kutta 4).

    ``Useq[k]`` is the input at t_0 + k h; ``Y[k]`` receives the outputs at t_0 + (k+1) h
    (the first row of outputs belongs to the end of the first step). ``x`` is updated in
    place. The evaluation that gives the outputs at a sample is the first stage of the
    next step, so a step costs four evaluations. If ``XX`` has rows, ``XX[k]`` receives
    the state and its derivative ``[x, x']`` at the same samples as ``Y``. With
    ``k1_valid`` the caller vouches that ``k1`` already holds x' at (x, Useq[0]), as the
    previous call left it, and the first evaluation is skipped.
    """
    nx = x.shape[0]
    nsteps = Useq.shape[0] - 1
    if not k1_valid:
        evaluate(free, x, Useq[0], P, J, G, Bw, M, rhs, qdd, k1, ydummy, False, False)
    for s in range(nsteps):
        U0 = Useq[s]
        U1 = Useq[s + 1]
        interpolate_inputs(U0, U1, 0.5, h, us, hermite)
        for i in range(nx):
            xs[i] = x[i] + 0.5 * h * k1[i]
        evaluate(free, xs, us, P, J, G, Bw, M, rhs, qdd, k2, ydummy, False, False)
        for i in range(nx):
            xs[i] = x[i] + 0.5 * h * k2[i]
        evaluate(free, xs, us, P, J, G, Bw, M, rhs, qdd, k3, ydummy, False, False)
        for i in range(nx):
            xs[i] = x[i] + h * k3[i]
        evaluate(free, xs, U1, P, J, G, Bw, M, rhs, qdd, k4, ydummy, False, False)
        for i in range(nx):
            x[i] += h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        evaluate(free, x, U1, P, J, G, Bw, M, rhs, qdd, k1, Y[s], True, False)
        if XX.shape[0]:
            for i in range(nx):
                XX[s, i] = x[i]
                XX[s, nx + i] = k1[i]
