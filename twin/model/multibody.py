"""The closed-chain multibody model of the MULTI car (paper eq. 1 to 4), compiled.

Six rigid bodies: the sledge s, the mounting frame with cabin bc, and per actuator the
passive (upper) part eu_i and the active (lower) part el_i. The open chain has 15
coordinates (eq. 2)::

    q^b = [x_s, y_s, z_s, alpha_s, beta_s, gamma_s, alpha_b, beta_b, gamma_b,
           l_1, beta_1, gamma_1, l_2, beta_2, gamma_2]

The closing condition (eq. 1) holds each actuator's guide-roller point S_ei on its rail
point, fixed in O. It is solved in closed form for (l_i, beta_i, gamma_i) at position
level, and by the 3x3 constraint Jacobian at velocity and acceleration level; this leaves
9 independent coordinates (sledge free on its guide springs) or 3 (sledge prescribed).

Newton-Euler equations of every body, projected on the independent coordinates with the
body Jacobians (Kane's form, so the constraint forces drop out), give eq. (3)::

    M(q) q'' = Q(q, q', u) - h(q, q')

with ``h`` the gyroscopic, Coriolis and centripetal terms and ``Q`` the applied forces:
gravity plus the travel acceleration of O, the bearing's torsional springs and dampers,
the actuator forces ``-f_i dl_i/dq``, and in the free variant the guide rollers and the
propulsion's hold in z. All vectors below are in O axes unless named otherwise.

The bearing torque on each Cardan coordinate q_j of bc (j = alpha_b, beta_b, gamma_b)
is, in Q of eq. (3)::

    T_j = -c_j q_j (1 + kappa_j q_j^2) - d_j q_j' - T_c,j tanh(q_j' / w_j)

The paper's bearing is the linear spring and damper (kappa = T_c = 0, the parameter
array's default, so the twin is unchanged). The tower emulator's plant may switch on a
cubic stiffness (``stiffness_nonlinearity``: kappa_j = k3 / q_ref^2, hardening for
k3 > 0) and a smoothed Coulomb friction (``friction``: torque T_c,j, smoothing rate
w_j); the potential energy of eq. (4)'s energy outputs then holds the cubic spring's
c_j (q_j^2 / 2 + kappa_j q_j^4 / 4); friction only dissipates.

Rotations are Cardan x-y-z, R = Rx Ry Rz; the bc rotation is relative to the sledge
about B_s, each actuator's Ry(beta_i) Rz(gamma_i) relative to bc about B_ei, and the
stroke l_i slides the active part along the actuator's x axis.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from twin.model import layout as L
from twin.model.vec import (
    JIT,
    add,
    axpy,
    col,
    cross,
    dot,
    inertia_apply,
    matmul,
    matTvec,
    matvec,
    rigid,
    rot_x,
    rot_y,
    rot_z,
    scale,
    sub,
)

# Jacobian slots of the workspace J[slot, k, :] (column k: d(velocity)/d(q'_k))
J_W_S, J_V_CS, J_V_BS, J_W_B, J_V_BE, J_W_EU, J_V_TMP, J_V_P0, J_V_PIMU, J_V_SU = range(10)
N_J = 10


@njit(**JIT)
def v3(a, i):
    return (a[i], a[i + 1], a[i + 2])


@njit(**JIT)
def jcol(J, slot, k):
    return (J[slot, k, 0], J[slot, k, 1], J[slot, k, 2])


@njit(**JIT)
def jset(J, slot, k, v):
    J[slot, k, 0] = v[0]
    J[slot, k, 1] = v[1]
    J[slot, k, 2] = v[2]


@njit(**JIT)
def point_jacobian(J, dst, src_v, src_w, r, n):
    """Columns of a point's velocity Jacobian: J_v(src) + J_w x r."""
    for k in range(n):
        jset(J, dst, k, add(jcol(J, src_v, k), cross(jcol(J, src_w, k), r)))


@njit(**JIT)
def jacobian_times(J, slot, qdd, n):
    s = (0.0, 0.0, 0.0)
    for k in range(n):
        s = axpy(qdd[k], jcol(J, slot, k), s)
    return s


@njit(**JIT)
def accumulate_body(M, rhs, J, B, sv, sw, n, m, R, d, a0, wd0, w, force, torque):
    """Add one body's projected Newton-Euler terms: M += J^T diag(m, I) J and
    rhs += J_v^T (F - m a0) + J_w^T (T - I wd0 - w x I w). ``B`` is scratch (n, 3)."""
    lin = sub(force, scale(a0, m))
    ang = matTvec(R, sub(torque, add(inertia_apply(R, d, wd0),
                                     cross(w, inertia_apply(R, d, w)))))
    for i in range(n):
        bi = matTvec(R, jcol(J, sw, i))  # angular Jacobian column in body axes
        B[i, 0] = bi[0]
        B[i, 1] = bi[1]
        B[i, 2] = bi[2]
    for i in range(n):
        vi = jcol(J, sv, i)
        rhs[i] += dot(vi, lin) + B[i, 0] * ang[0] + B[i, 1] * ang[1] + B[i, 2] * ang[2]
        for j in range(i, n):
            val = (m * dot(vi, jcol(J, sv, j)) + d[0] * B[i, 0] * B[j, 0]
                   + d[1] * B[i, 1] * B[j, 1] + d[2] * B[i, 2] * B[j, 2])
            M[i, j] += val
            if j != i:
                M[j, i] += val


@njit(**JIT)
def cholesky_solve(M, b, x, n):
    """Solve M x = b for symmetric positive definite M (overwritten by its factor)."""
    for j in range(n):
        s = M[j, j]
        for k in range(j):
            s -= M[j, k] * M[j, k]
        if s <= 0.0:
            s = 1e-300  # never for a physical mass matrix; keeps NaN out of the stream
        M[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            s = M[i, j]
            for k in range(j):
                s -= M[i, k] * M[j, k]
            M[i, j] = s / M[j, j]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= M[i, k] * x[k]
        x[i] = s / M[i, i]
    for i in range(n - 1, -1, -1):
        s = x[i]
        for k in range(i + 1, n):
            s -= M[k, i] * x[k]
        x[i] = s / M[i, i]


@njit(**JIT)
def cardan_axes(Rp, a, b):
    """Axes (outer axes) of a Cardan x-y-z joint on a parent with rotation Rp, and the
    intermediate rotations: (u1, u2, u3, Rp Rx, Rp Rx Ry)."""
    Rpx = matmul(Rp, rot_x(a))
    Rpxy = matmul(Rpx, rot_y(b))
    return col(Rp, 0), col(Rpx, 1), col(Rpxy, 2), Rpx, Rpxy


@njit(**JIT)
def joint_rate_terms(w_parent, u1, r1, u2, r2, u3, r3):
    """Angular velocity of a 3-axis joint's child and the velocity-product part of its
    angular acceleration: sum_k (w_{k-1} x u_k) r_k, w_0 = w_parent (eq. 3's k terms)."""
    w1 = axpy(r1, u1, w_parent)
    w2 = axpy(r2, u2, w1)
    w3 = axpy(r3, u3, w2)
    wd = add(add(cross(w_parent, scale(u1, r1)), cross(w1, scale(u2, r2))),
             cross(w2, scale(u3, r3)))
    return w3, wd


@njit(**JIT)
def evaluate(free, x, U, P, J, G, Bw, M, rhs, qdd, xdot, Y, want_y, assemble_only):
    """Right-hand side of eq. (3) and, if ``want_y``, the outputs of eq. (4).

    Parameters
    ----------
    free : bool
        True: the sledge is free on its guide springs, x = [q (9), q' (9)].
        False: the sledge motion is prescribed by U, x = [alpha_b, beta_b, gamma_b, rates].
    x : state; U : inputs (layout ``U_*``); P : parameters (layout ``P_*``).
    J, G, Bw, M, rhs, qdd : workspaces (n = 9 or 3 columns).
    xdot : out, [q', q'']; Y : out, outputs (layout ``Y_*``).
    assemble_only : bool
        Stop after assembling M and rhs = Q - h (for linearization and checks).
    """
    n = 9 if free else 3
    o = 6 if free else 0
    g = P[L.P_G]
    acc_travel = U[L.U_TRAVEL_ACC]
    g_eff = (0.0, 0.0, -(g + acc_travel))  # gravity plus O's acceleration (fictitious)
    for i in range(n):
        rhs[i] = 0.0
        for j in range(n):
            M[i, j] = 0.0
    for k in range(n):  # the other slots are written whole before they are read
        jset(J, J_W_S, k, (0.0, 0.0, 0.0))
        jset(J, J_V_CS, k, (0.0, 0.0, 0.0))

    # ---- sledge: pose of C_s and Cardan rotation R_s ---------------------------------
    if free:
        sq = v3(x, 0)
        sa = v3(x, 3)
        sqd = v3(x, n)
        sad = v3(x, n + 3)
        sqdd = (0.0, 0.0, 0.0)
        sadd = (0.0, 0.0, 0.0)
    else:
        sq = v3(U, L.U_SQ)
        sa = v3(U, L.U_SQ + 3)
        sqd = v3(U, L.U_SQD)
        sad = v3(U, L.U_SQD + 3)
        sqdd = v3(U, L.U_SQDD)
        sadd = v3(U, L.U_SQDD + 3)
    I3 = (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)
    e1, e2, e3, _Rx, Rxy = cardan_axes(I3, sa[0], sa[1])
    Rs = matmul(Rxy, rot_z(sa[2]))
    w_s, wd0_s = joint_rate_terms((0.0, 0.0, 0.0), e1, sad[0], e2, sad[1], e3, sad[2])
    wd0_s = add(wd0_s, add(add(scale(e1, sadd[0]), scale(e2, sadd[1])), scale(e3, sadd[2])))
    Cs = add(v3(P, L.P_CS0), sq)
    v_Cs = sqd
    a0_Cs = sqdd
    if free:
        jset(J, J_V_CS, 0, (1.0, 0.0, 0.0))
        jset(J, J_V_CS, 1, (0.0, 1.0, 0.0))
        jset(J, J_V_CS, 2, (0.0, 0.0, 1.0))
        jset(J, J_W_S, 3, e1)
        jset(J, J_W_S, 4, e2)
        jset(J, J_W_S, 5, e3)

    m_s = P[L.P_MASS + L.BODY_SLEDGE]
    m_bc = P[L.P_MASS + L.BODY_FRAME]
    m_eu = P[L.P_MASS + L.BODY_PASSIVE]
    m_el = P[L.P_MASS + L.BODY_ACTIVE]
    e_pot = 0.0

    if free:
        # guide rollers (rail offsets enter here) and the propulsion's hold in z
        k_g = P[L.P_GUIDE_K]
        d_g = P[L.P_GUIDE_D]
        F = scale(g_eff, m_s)
        T = (0.0, 0.0, 0.0)
        for j in range(L.N_ROLLERS):
            p = v3(P, L.P_ROLLERS + 6 * j)
            nrm = v3(P, L.P_ROLLERS + 6 * j + 3)
            r = matvec(Rs, p)
            dev = dot(nrm, sub(sub(add(Cs, r), v3(P, L.P_CS0)), p)) - U[L.U_RAIL + j]
            rate = dot(nrm, add(v_Cs, cross(w_s, r))) - U[L.U_RAILD + j]
            Fj = scale(nrm, -(k_g * dev + d_g * rate))
            F = add(F, Fj)
            T = add(T, cross(r, Fj))
            e_pot += 0.5 * k_g * dev * dev
        zs = sq[2]
        f_hold = P[L.P_MASS_TOTAL] * (g + acc_travel)
        F = add(F, (0.0, 0.0, f_hold - P[L.P_PROP_K] * zs - P[L.P_PROP_D] * sqd[2]))
        e_pot += 0.5 * P[L.P_PROP_K] * zs * zs - f_hold * zs + m_s * g * Cs[2]
        accumulate_body(M, rhs, J, Bw, J_V_CS, J_W_S, n, m_s, Rs,
                        v3(P, L.P_INERTIA + 3 * L.BODY_SLEDGE), a0_Cs, wd0_s, w_s, F, T)

    # sledge IMU point S_u
    # the output points are needed at output samples only, not at every RK stage
    a0_Su = a0_P0 = a0_Pi = (0.0, 0.0, 0.0)
    if want_y:
        r_su = matvec(Rs, v3(P, L.P_CS_TO_SU))
        a0_Su = add(add(a0_Cs, cross(wd0_s, r_su)), rigid(w_s, r_su))
        point_jacobian(J, J_V_SU, J_V_CS, J_W_S, r_su, n)

    # ---- bearing B_s and frame + cabin ----------------------------------------------
    r_bs = matvec(Rs, v3(P, L.P_CS_TO_BS))
    Bs = add(Cs, r_bs)
    v_Bs = add(v_Cs, cross(w_s, r_bs))
    a0_Bs = add(add(a0_Cs, cross(wd0_s, r_bs)), rigid(w_s, r_bs))
    point_jacobian(J, J_V_BS, J_V_CS, J_W_S, r_bs, n)

    qb = v3(x, o)
    qbd = v3(x, n + o)
    u1, u2, u3, _Rsx, Rsxy = cardan_axes(Rs, qb[0], qb[1])
    Rb = matmul(Rsxy, rot_z(qb[2]))
    w_rel, wd_rel = joint_rate_terms(w_s, u1, qbd[0], u2, qbd[1], u3, qbd[2])
    w_b = w_rel
    wd0_b = add(wd0_s, wd_rel)
    for k in range(n):
        jset(J, J_W_B, k, jcol(J, J_W_S, k))
    jset(J, J_W_B, o, u1)
    jset(J, J_W_B, o + 1, u2)
    jset(J, J_W_B, o + 2, u3)

    r_c = matvec(Rb, v3(P, L.P_BS_TO_CBC))
    a0_c = add(add(a0_Bs, cross(wd0_b, r_c)), rigid(w_b, r_c))
    point_jacobian(J, J_V_TMP, J_V_BS, J_W_B, r_c, n)
    accumulate_body(M, rhs, J, Bw, J_V_TMP, J_W_B, n, m_bc, Rb,
                    v3(P, L.P_INERTIA + 3 * L.BODY_FRAME), a0_c, wd0_b, w_b,
                    scale(g_eff, m_bc), (0.0, 0.0, 0.0))
    e_pot += m_bc * g * add(Bs, r_c)[2]

    if want_y:
        r_p0 = matvec(Rb, v3(P, L.P_BS_TO_P0))
        a0_P0 = add(add(a0_Bs, cross(wd0_b, r_p0)), rigid(w_b, r_p0))
        point_jacobian(J, J_V_P0, J_V_BS, J_W_B, r_p0, n)
        r_pi = matvec(Rb, v3(P, L.P_BS_TO_PIMU))
        a0_Pi = add(add(a0_Bs, cross(wd0_b, r_pi)), rigid(w_b, r_pi))
        point_jacobian(J, J_V_PIMU, J_V_BS, J_W_B, r_pi, n)

    # bearing B_s: torsional spring and damper on each Cardan coordinate (part of Q in
    # eq. 3), with the emulator's effects (zero in the twin, which then is the paper's):
    # T_j = -c_j q_j (1 + kappa_j q_j^2) - d_j q_j' - T_c,j tanh(q_j' / w_j)
    for j in range(3):
        c = P[L.P_C + j]
        kappa = P[L.P_C3 + j]
        q2 = qb[j] * qb[j]
        rhs[o + j] -= c * qb[j] * (1.0 + kappa * q2) + P[L.P_D + j] * qbd[j]
        e_pot += 0.5 * c * qb[j] * qb[j] + 0.25 * c * kappa * q2 * q2
        t_c = P[L.P_FRICTION_T + j]
        if t_c != 0.0:  # Coulomb friction, smoothed: dissipative, no potential
            rhs[o + j] -= t_c * math.tanh(qbd[j] / P[L.P_FRICTION_W + j])

    # ---- actuators: closing condition (eq. 1) and their two bodies --------------------
    for i in range(2):
        base = L.P_ACT + i * L.P_ACT_SIZE
        r_be = matvec(Rb, v3(P, base + L.A_BE))
        Be = add(Bs, r_be)
        v_Be = add(v_Bs, cross(w_b, r_be))
        a0_Be = add(add(a0_Bs, cross(wd0_b, r_be)), rigid(w_b, r_be))
        point_jacobian(J, J_V_BE, J_V_BS, J_W_B, r_be, n)

        # position level, closed form: Ry(beta) Rz(gamma) [l + wx, wy, wz] = R_b^T (S - B_e)
        w_se = v3(P, base + L.A_SE)
        dv = matTvec(Rb, sub(v3(P, base + L.A_RAIL), Be))
        # (cos, sin) come straight from the geometry: no trigonometric call on this path
        rho2_xz = dv[0] * dv[0] + dv[2] * dv[2]
        X = -math.sqrt(rho2_xz - w_se[2] * w_se[2])
        cb = (X * dv[0] + w_se[2] * dv[2]) / rho2_xz
        sb = (w_se[2] * dv[0] - X * dv[2]) / rho2_xz
        rho2_xy = X * X + dv[1] * dv[1]
        Lx = -math.sqrt(rho2_xy - w_se[1] * w_se[1])
        cg = (Lx * X + w_se[1] * dv[1]) / rho2_xy
        sg = (Lx * dv[1] - w_se[1] * X) / rho2_xy
        stroke = Lx - w_se[0]
        Rby = matmul(Rb, (cb, 0.0, sb, 0.0, 1.0, 0.0, -sb, 0.0, cb))
        Reu = matmul(Rby, (cg, -sg, 0.0, sg, cg, 0.0, 0.0, 0.0, 1.0))
        u_beta = col(Rb, 1)
        u_gamma = col(Rby, 2)
        u_l = col(Reu, 0)
        dS = matvec(Reu, (Lx, w_se[1], w_se[2]))
        a_beta = cross(u_beta, dS)
        a_gamma = cross(u_gamma, dS)

        # velocity level: A p' = -(v_Be + w_b x dS), A = [u_l, u_beta x dS, u_gamma x dS]
        # rows of -A^-1 (A's columns u_l, a_beta, a_gamma): one factorization, many solves
        det = -dot(u_l, cross(a_beta, a_gamma))
        ia0 = scale(cross(a_beta, a_gamma), 1.0 / det)
        ia1 = scale(cross(a_gamma, u_l), 1.0 / det)
        ia2 = scale(cross(u_l, a_beta), 1.0 / det)
        rv = add(v_Be, cross(w_b, dS))
        pd = (dot(ia0, rv), dot(ia1, rv), dot(ia2, rv))
        for k in range(n):
            rigid_k = add(jcol(J, J_V_BE, k), cross(jcol(J, J_W_B, k), dS))
            G[i, 0, k] = dot(ia0, rigid_k)
            G[i, 1, k] = dot(ia1, rigid_k)
            G[i, 2, k] = dot(ia2, rigid_k)
        ld, betad, gammad = pd[0], pd[1], pd[2]
        w_eu = axpy(gammad, u_gamma, axpy(betad, u_beta, w_b))
        wd_joint = add(cross(w_b, scale(u_beta, betad)),
                       cross(axpy(betad, u_beta, w_b), scale(u_gamma, gammad)))

        # acceleration level: A p'' = -(J q'' + bias)
        bias = add(add(a0_Be, cross(add(wd0_b, wd_joint), dS)),
                   add(rigid(w_eu, dS), scale(cross(w_eu, u_l), 2.0 * ld)))
        p0dd = (dot(ia0, bias), dot(ia1, bias), dot(ia2, bias))
        wd0_eu = add(add(wd0_b, wd_joint),
                     add(scale(u_beta, p0dd[1]), scale(u_gamma, p0dd[2])))
        for k in range(n):
            jset(J, J_W_EU, k, add(jcol(J, J_W_B, k),
                                   add(scale(u_beta, G[i, 1, k]), scale(u_gamma, G[i, 2, k]))))

        # passive part eu: rotates with the joint, no stroke
        r_eu = matvec(Reu, v3(P, base + L.A_CEU))
        a0_eu = add(add(a0_Be, cross(wd0_eu, r_eu)), rigid(w_eu, r_eu))
        point_jacobian(J, J_V_TMP, J_V_BE, J_W_EU, r_eu, n)
        accumulate_body(M, rhs, J, Bw, J_V_TMP, J_W_EU, n, m_eu, Reu,
                        v3(P, L.P_INERTIA + 3 * L.BODY_PASSIVE), a0_eu, wd0_eu, w_eu,
                        scale(g_eff, m_eu), (0.0, 0.0, 0.0))
        e_pot += m_eu * g * add(Be, r_eu)[2]

        # active part el: same rotation, slid by the stroke along u_l
        hc = v3(P, base + L.A_CEL)
        r_el = matvec(Reu, (hc[0] + stroke, hc[1], hc[2]))
        a0_el = add(add(add(a0_Be, cross(wd0_eu, r_el)), rigid(w_eu, r_el)),
                    add(scale(cross(w_eu, u_l), 2.0 * ld), scale(u_l, p0dd[0])))
        point_jacobian(J, J_V_TMP, J_V_BE, J_W_EU, r_el, n)
        for k in range(n):
            jset(J, J_V_TMP, k, axpy(G[i, 0, k], u_l, jcol(J, J_V_TMP, k)))
        accumulate_body(M, rhs, J, Bw, J_V_TMP, J_W_EU, n, m_el, Reu,
                        v3(P, L.P_INERTIA + 3 * L.BODY_ACTIVE), a0_el, wd0_eu, w_eu,
                        scale(g_eff, m_el), (0.0, 0.0, 0.0))
        e_pot += m_el * g * add(Be, r_el)[2]

        # the actuator force does the work -f dl (f > 0 pushes the frame to +x)
        f = P[L.P_FORCE_SIGN] * U[L.U_F + i]
        for k in range(n):
            rhs[k] -= f * G[i, 0, k]

        if want_y:
            Y[L.Y_STROKE + i] = stroke
            Y[L.Y_STROKE_RATE + i] = ld
            Y[L.Y_ACT_BETA + i] = math.atan2(sb, cb)
            Y[L.Y_ACT_GAMMA + i] = math.atan2(sg, cg)

    if want_y:
        e_kin = 0.0
        for i in range(n):
            for j in range(n):
                e_kin += 0.5 * x[n + i] * M[i, j] * x[n + j]
        Y[L.Y_E_KIN] = e_kin
        Y[L.Y_E_POT] = e_pot
    if assemble_only:
        return

    cholesky_solve(M, rhs, qdd, n)
    for i in range(n):
        xdot[i] = x[n + i]
        xdot[n + i] = qdd[i]

    if want_y:
        travel = (0.0, 0.0, acc_travel)
        up_g = (0.0, 0.0, g)
        a_P0 = add(add(a0_P0, jacobian_times(J, J_V_P0, qdd, n)), travel)
        a_Pi = add(add(a0_Pi, jacobian_times(J, J_V_PIMU, qdd, n)), travel)
        a_Su = add(add(a0_Su, jacobian_times(J, J_V_SU, qdd, n)), travel)
        R_cab = matmul(Rb, v9(P, L.P_MOUNT_CABIN))
        R_sl = matmul(Rs, v9(P, L.P_MOUNT_SLEDGE))
        put3(Y, L.Y_A_P0, a_P0)
        put3(Y, L.Y_A_SU, a_Su)
        put3(Y, L.Y_CABIN_F, matTvec(R_cab, add(a_Pi, up_g)))
        put3(Y, L.Y_CABIN_W, matTvec(R_cab, w_b))
        put3(Y, L.Y_SLEDGE_F, matTvec(R_sl, add(a_Su, up_g)))
        put3(Y, L.Y_SLEDGE_W, matTvec(R_sl, w_s))


@njit(**JIT)
def v9(a, i):
    return (a[i], a[i + 1], a[i + 2], a[i + 3], a[i + 4], a[i + 5], a[i + 6], a[i + 7],
            a[i + 8])


@njit(**JIT)
def put3(a, i, v):
    a[i] = v[0]
    a[i + 1] = v[1]
    a[i + 2] = v[2]


class Workspace:
    """Scratch arrays of one model instance (not shared between threads)."""

    def __init__(self, free: bool):
        self.free = bool(free)
        self.n = 9 if free else 3
        n = self.n
        self.J = np.zeros((N_J, n, 3))
        self.G = np.zeros((2, 3, n))
        self.Bw = np.zeros((n, 3))
        self.M = np.zeros((n, n))
        self.rhs = np.zeros(n)
        self.qdd = np.zeros(n)
        self.xdot = np.zeros(2 * n)
        self.Y = np.zeros(L.N_Y)

    def evaluate(self, x: np.ndarray, U: np.ndarray, P: np.ndarray, want_y: bool = True):
        """(x', y) at one state and input; copies, for Python callers."""
        evaluate(self.free, x, U, P, self.J, self.G, self.Bw, self.M, self.rhs, self.qdd, self.xdot,
                 self.Y, want_y, False)
        return self.xdot.copy(), self.Y.copy()

    def mass_matrix(self, x: np.ndarray, U: np.ndarray, P: np.ndarray) -> np.ndarray:
        """M(q) of eq. (3) (evaluated before the solve factors it)."""
        evaluate(self.free, x, U, P, self.J, self.G, self.Bw, self.M, self.rhs, self.qdd, self.xdot,
                 self.Y, False, True)
        return self.M.copy()

    def generalized_forces(self, x: np.ndarray, U: np.ndarray, P: np.ndarray) -> np.ndarray:
        """Q - h of eq. (3): the right-hand side M(q) q'' equals."""
        evaluate(self.free, x, U, P, self.J, self.G, self.Bw, self.M, self.rhs, self.qdd, self.xdot,
                 self.Y, False, True)
        return self.rhs.copy()
