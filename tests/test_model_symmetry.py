"""Mirror symmetry in y, and the 3-DOF twin against the 9-DOF free model.

The parameter set is symmetric under the mirror y -> -y (actuator 1 at -y, actuator 2 at
+y, everything else on y = 0, principal inertia axes along O). Mirroring maps f1 onto f2
and the acceleration (ax, ay, az) onto (ax, -ay, az). So the response to f2 must be the
mirrored response to f1, in the linear FRF and in a nonlinear simulation.

The twin is the same mechanics as the free model with the sledge motion prescribed: fed
with the sledge motion of a free-sledge run, it must give the same bearing motion and
the same P0 acceleration.
"""

import numpy as np

from twin.model import layout as L
from twin.sim.stepper import Stepper

MIRROR = np.array([1.0, -1.0, 1.0])
F_HZ = np.arange(1.0, 30.01, 0.5)


def test_geometry_is_mirror_symmetric(params):
    """Precondition of the tests below: the derived points are mirror images."""
    pts = params.points
    for name in ("Be", "Se"):
        np.testing.assert_allclose(pts[f"{name}2_O"], pts[f"{name}1_O"] * MIRROR, atol=1e-15)
    assert pts["Be1_O"][1] < 0 < pts["Be2_O"][1]


def test_linear_frf_mirror(twin_linear):
    """H(f2 -> P0) = diag(1, -1, 1) H(f1 -> P0) over 1..30 Hz, to 1e-6 of its size;
    likewise for the cabin IMU reading (S_u does not move in the twin: sledge at rest)."""
    for point in ("P0", "cabin_imu"):
        H1 = twin_linear.frf(F_HZ, "f1", point)
        H2 = twin_linear.frf(F_HZ, "f2", point)
        scale = np.abs(H1).max()
        assert np.abs(H1[:, 1]).max() > 1e-3 * scale  # ay is excited: the test can fail
        assert np.max(np.abs(H2 - H1 * MIRROR)) < 1e-6 * scale


def test_nonlinear_response_mirror(twin_model):
    """A 400 N, 9.5 Hz sine on f1 and the same on f2 (nonlinear stepper, 2 s): a_P0 of
    the second equals the mirrored a_P0 of the first, sample by sample."""
    dt = 1e-3
    t = dt * np.arange(1, 2001)
    s = 400 * np.sin(2 * np.pi * 9.5 * t)
    Y1 = Stepper(twin_model, dt).run(twin_model.input_sequence(len(t), f_N=np.c_[s, 0 * s]))
    Y2 = Stepper(twin_model, dt).run(twin_model.input_sequence(len(t), f_N=np.c_[0 * s, s]))
    a1, a2 = Y1[:, L.Y_A_P0:L.Y_A_P0 + 3], Y2[:, L.Y_A_P0:L.Y_A_P0 + 3]
    scale = np.abs(a1).max()
    assert np.abs(a1[:, 1]).max() > 0.01 * scale
    assert np.max(np.abs(a2 - a1 * MIRROR)) < 1e-9 * scale
    # the strokes swap
    np.testing.assert_allclose(Y2[:, L.Y_STROKE], Y1[:, L.Y_STROKE + 1], atol=1e-12)


def test_twin_equals_free_model_pointwise(twin_model, free_model):
    """At any free-model state, the twin given the free sledge's pose, velocity and
    acceleration computes the same bearing accelerations and the same outputs at P0
    (rtol 1e-9): the 3-DOF twin is the 9-DOF model's bearing subsystem."""
    rng = np.random.default_rng(5)
    for _ in range(20):
        q = np.r_[rng.uniform(-1e-3, 1e-3, 6), rng.uniform(-5e-3, 5e-3, 3)]
        qd = rng.normal(0, 0.02, 9)
        U = free_model.inputs(f_N=rng.normal(0, 300, 2), rail_m=rng.normal(0, 1e-4, 6))
        xd, yf = free_model.evaluate(free_model.state(q, qd), U)
        Ut = twin_model.inputs(f_N=U[L.U_F:L.U_F + 2], sledge_q=q[:6], sledge_qd=qd[:6],
                               sledge_qdd=xd[9:15])
        xdt, yt = twin_model.evaluate(twin_model.state(q[6:], qd[6:]), Ut)
        np.testing.assert_allclose(xdt[3:], xd[15:], rtol=1e-9, atol=1e-9 * np.abs(xd[15:]).max())
        for sl in (slice(L.Y_A_P0, L.Y_A_P0 + 3), slice(L.Y_STROKE, L.Y_ACT_GAMMA + 2)):
            np.testing.assert_allclose(yt[sl], yf[sl], rtol=1e-9,
                                       atol=1e-9 * np.abs(yf[sl]).max())


def test_twin_follows_free_model_trajectory(twin_model, free_model):
    """Along a 1 s free-sledge run (forces and rail unevenness, stepper at 0.5 ms), the
    twin fed with the recorded sledge motion (q, q', q'') reproduces the bearing angles
    to 1e-6 and a_P0 to 1e-5 of their ranges."""
    dt = 5e-4
    t = dt * np.arange(1, 2001)
    w = 2 * np.pi * np.array([3.0, 4.0, 5.0, 6.0, 7.0, 8.0])
    U = free_model.input_sequence(
        len(t), f_N=np.c_[300 * np.sin(2 * np.pi * 9.5 * t), 200 * np.sin(2 * np.pi * 4 * t)],
        rail_m=2e-4 * np.sin(np.outer(t, w)), rail_rate_m_s=2e-4 * w * np.cos(np.outer(t, w)))
    stf = Stepper(free_model, dt)
    x_free = [stf.x.copy()]
    Yf = []
    for u in U:
        Yf.append(stf.step(u))
        x_free.append(stf.x.copy())
    x_free, Yf = np.array(x_free), np.array(Yf)
    u_all = np.vstack([free_model.inputs(), U])
    qdd = np.array([free_model.evaluate(x, u)[0][9:15] for x, u in zip(x_free, u_all, strict=True)])
    Ut = twin_model.input_sequence(len(x_free), f_N=u_all[:, :2], sledge_q=x_free[:, :6],
                                   sledge_qd=x_free[:, 9:15], sledge_qdd=qdd)
    stt = Stepper(twin_model, dt, x0=np.r_[x_free[0, 6:9], x_free[0, 15:18]], u0=Ut[0])
    Yt, x_twin = [], []
    for u in Ut[1:]:
        Yt.append(stt.step(u))
        x_twin.append(stt.x.copy())
    Yt, x_twin = np.array(Yt), np.array(x_twin)
    qb_free = x_free[1:, 6:9]
    assert np.abs(x_twin[:, :3] - qb_free).max() < 1e-6 * np.ptp(qb_free, axis=0).max()
    a_err = np.abs(Yt[:, :3] - Yf[:, :3]).max()
    assert a_err < 1e-5 * np.abs(Yf[:, :3]).max(), a_err
