"""Linearization about the static equilibrium (paper eq. 5, 6) and modal analysis.

Physical facts checked: the bearing springs dominate the stiffness and gravity adds
only terms of the order of the frame's pendulum stiffness m g h (< 1 % of c, as the
paper says when it drops them); the stiffness is symmetric (a potential); the damping is
exactly the bearing dampers; the mass matrix is symmetric positive definite; the
state-space form is the second-order form rewritten; the twin has three lightly damped
modes; at low frequency the acceleration of P0 is -(2 pi f)^2 times the static
deflection K^-1 B f mapped to P0 by the rigid-body lever of the bearing rotation.
"""

import numpy as np
import pytest
from scipy import linalg

from twin.model.car import CarModel
from twin.model.linear import linearize


def test_stiffness_is_diag_c_plus_small_gravity_terms(twin_linear, params):
    c = np.asarray(params["bearing.c_Nm_per_rad"])
    K, Kg = twin_linear.K, twin_linear.K_gravity
    np.testing.assert_allclose(K - Kg, np.diag(c), rtol=0, atol=1e-9 * c.max())
    assert np.all(np.abs(Kg) < 0.01 * c.min())          # eq. (6): < 1 %
    np.testing.assert_allclose(np.diag(K), c, rtol=0.01)
    assert np.abs(Kg).max() > 1e-4 * c.min()             # they are there, and shown


def test_gravity_terms_are_pendulum_stiffness(twin_linear, params):
    """The frame's COG hangs h = 0.916 m below B_s: tilting it about x or y gives a
    gravity stiffness of about m_bc g h (the actuators change it a little); yaw about
    the vertical axis has none."""
    m, g = params["bodies.frame_cabin.mass_kg"], params.g
    h = -params["geometry.Bs_to_Cbc_m"][2]
    Kg = twin_linear.K_gravity
    for k in (0, 1):
        assert 0.5 * m * g * h < Kg[k, k] < 2.0 * m * g * h, Kg
    assert abs(Kg[2, 2]) < 0.01 * m * g * h


def test_gravity_terms_scale_with_g(params):
    """They are gravity terms: doubling g doubles them (within 2 %)."""
    Kg1 = linearize(CarModel(params, "twin")).K_gravity
    Kg2 = linearize(CarModel(params.replace(**{"gravity.g_m_per_s2": 2 * params.g}),
                             "twin")).K_gravity
    big = np.abs(Kg1) > 0.05 * np.abs(Kg1).max()
    np.testing.assert_allclose(Kg2[big], 2 * Kg1[big], rtol=0.02)


def test_symmetric_stiffness_damping_mass(twin_linear, params):
    K, D, M = twin_linear.K, twin_linear.D, twin_linear.M
    np.testing.assert_allclose(K, K.T, atol=1e-9 * np.abs(K).max())
    d = np.asarray(params["bearing.d_Nms_per_rad"])
    np.testing.assert_allclose(D, np.diag(d), atol=1e-6 * d.max())
    np.testing.assert_allclose(M, M.T, atol=1e-12 * np.abs(M).max())
    assert np.all(linalg.eigvalsh(M) > 0)


def test_mass_matrix_order_of_magnitude(twin_linear, params):
    """M's diagonal is at least the frame's inertia about B_s (I + m r^2 about that
    axis, parallel-axis theorem), and the actuators add only tens of percent."""
    m = params["bodies.frame_cabin.mass_kg"]
    I = np.asarray(params["bodies.frame_cabin.inertia_kgm2"])
    r = np.asarray(params["geometry.Bs_to_Cbc_m"])
    I_bs = I + m * (r @ r - r**2)
    M = twin_linear.M
    assert np.all(np.diag(M) > I_bs) and np.all(np.diag(M) < 1.5 * I_bs), (np.diag(M), I_bs)


def test_state_space_is_second_order_form(twin_linear):
    lm = twin_linear
    n = lm.M.shape[0]
    Minv = linalg.inv(lm.M)
    A, B = lm.A_ss, lm.B_ss
    np.testing.assert_allclose(A[:n, :n], 0, atol=1e-9)
    np.testing.assert_allclose(A[:n, n:], np.eye(n), atol=1e-9)
    np.testing.assert_allclose(A[n:, :n], -Minv @ lm.K, rtol=1e-6,
                               atol=1e-6 * np.abs(Minv @ lm.K).max())
    np.testing.assert_allclose(A[n:, n:], -Minv @ lm.D, rtol=1e-6,
                               atol=1e-6 * np.abs(Minv @ lm.D).max())
    np.testing.assert_allclose(B[:n], 0, atol=1e-12)
    np.testing.assert_allclose(B[n:], Minv @ lm.B, rtol=1e-6,
                               atol=1e-6 * np.abs(Minv @ lm.B).max())


def test_three_lightly_damped_modes(twin_linear):
    """The twin has three modes (the paper's three natural frequencies) in the 1-30 Hz
    band it identified, damping ratios of a few percent, and each mode satisfies the
    quadratic eigenproblem (K - w^2 M + i w D) phi = 0 with its complex eigenvalue."""
    modes = twin_linear.modes()
    assert len(modes) == 3
    for md in modes:
        assert 1.0 < md.f_hz < 30.0
        assert 0.02 < md.zeta < 0.15
        assert np.max(np.abs(md.shape)) == pytest.approx(1.0)
    lm = twin_linear
    lam = linalg.eigvals(np.block([[np.zeros((3, 3)), np.eye(3)], [-lm.K, -lm.D]]),
                         np.block([[np.eye(3), np.zeros((3, 3))], [np.zeros((3, 3)), lm.M]]))
    lam = lam[lam.imag > 0]
    np.testing.assert_allclose(sorted(np.abs(lam) / (2 * np.pi)), [m.f_hz for m in modes],
                               rtol=1e-9)
    # undamped estimate: sqrt(c / M_kk) for the nearly uncoupled pitch mode (beta)
    beta_mode = max(modes, key=lambda md: abs(md.shape[1]))
    f_est = np.sqrt(lm.K[1, 1] / lm.M[1, 1]) / (2 * np.pi)
    assert beta_mode.f_hz == pytest.approx(f_est, rel=0.02)


def _p0_lever(params):
    """d(P0)/d(alpha_b, beta_b, gamma_b) at rest: omega x r for a rotation about B_s."""
    r = np.asarray(params["geometry.Bs_to_Cbc_m"]) - np.asarray(params["geometry.P0_to_Cbc_m"])
    return np.column_stack([np.cross(e, r) for e in np.eye(3)])


def test_low_frequency_limit_is_static_compliance(twin_linear, params):
    """a_P0(f) -> -(2 pi f)^2 J_P0 K^-1 B as f -> 0 (0.05 Hz: within 0.1 %)."""
    f = 0.05
    H = twin_linear.frf([f], "f1", "P0")[0]
    static = _p0_lever(params) @ linalg.solve(twin_linear.K, twin_linear.B[:, 0])
    expected = -(2 * np.pi * f) ** 2 * static
    np.testing.assert_allclose(H, expected, rtol=1e-3, atol=1e-3 * np.abs(expected).max())
    # and it decays like f^2
    H2 = twin_linear.frf([f / 2], "f1", "P0")[0]
    np.testing.assert_allclose(H2, H / 4, rtol=2e-3, atol=2e-3 * np.abs(H).max())


def test_input_matrix_levers(twin_linear, params):
    """B holds the levers of f1, f2 to B_s: the yaw and pitch entries are about the
    y and z offsets of B_e (0.538 m, 1.332 m), with f1 at -y turning the frame +gamma."""
    be = np.asarray(params["geometry.Bs_to_Be_m"])
    B = twin_linear.B
    assert B[2, 0] == pytest.approx(be[1], rel=0.1) and B[2, 1] == pytest.approx(-be[1], rel=0.1)
    assert B[1, 0] == pytest.approx(-be[2], rel=0.1) and B[1, 1] == pytest.approx(-be[2], rel=0.1)


def test_second_order_frf_matches_state_space(twin_linear):
    """The output matrices in second-order form (what identification fits with) give the
    state-space response again, for the kinematic P0 output and the cabin IMU (whose
    C_q carries the g-tilt terms)."""
    from twin.model.linear import frf_second_order
    f = np.arange(1.0, 30.5, 0.5)
    lin = twin_linear
    for point in ("P0", "cabin_imu"):
        C_q, C_qd, C_qdd = lin.output_second_order(point)
        H2 = frf_second_order(lin.M, lin.K, lin.D, lin.B, C_q, C_qd, C_qdd, f)
        for j, name in enumerate(("f1", "f2")):
            H1 = lin.frf(f, name, point)
            assert np.max(np.abs(H2[:, :, j] - H1)) < 1e-9 * np.max(np.abs(H1))
    assert abs(abs(lin.output_second_order("cabin_imu")[0]).max() - lin.model.params.g) < 0.1


def test_one_linearization_serves_the_integrator_the_gap_and_the_fit(twin_model, twin_linear):
    """The exponential integrator, the gap diagnosis' linear twin and the fit's
    linearization hold the same A, B, C, D (one function and one set of steps), and its
    B is the second-order form's M^-1 B on the force columns."""
    from twin.gap.linear_twin import LinearTwin
    from twin.model import layout as L
    from twin.model.linear import TWIN_INPUTS, state_space
    from twin.sim.exponential import ExponentialStepper

    ss = state_space(twin_model)
    stepper = ExponentialStepper(twin_model, 1e-3)
    outputs = np.arange(L.Y_CABIN_F, L.Y_CABIN_F + 3)
    gap = LinearTwin(twin_model, 1e-3, outputs)
    for a, b in ((stepper.A, ss.A), (stepper.B, ss.B), (gap.A, ss.A), (gap.B, ss.B),
                 (gap.C, ss.C[outputs]), (gap.D, ss.D[outputs]),
                 (twin_linear.A_ss, ss.A), (twin_linear.C_ss, ss.C)):
        np.testing.assert_array_equal(a, b)
    forces = [list(TWIN_INPUTS).index(j) for j in (L.U_F, L.U_F + 1)]
    np.testing.assert_array_equal(twin_linear.B_ss, ss.B[:, forces])
    np.testing.assert_array_equal(twin_linear.D_ss, ss.D[:, forces])
    n = twin_model.n
    np.testing.assert_allclose(ss.B[n:, forces], linalg.solve(twin_linear.M, twin_linear.B),
                               rtol=1e-6)
