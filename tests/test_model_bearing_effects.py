"""The bearing effects the tower emulator switches on inside the mechanics.

``stiffness_nonlinearity`` and ``friction`` (twin.tower.effects.set_bearing_effects) set
the bearing torque on each Cardan coordinate of the frame to
-c q (1 + kappa q^2) - d q' - T_c tanh(q' / w) (twin.model.multibody, Q of eq. 3). At zero
strength the model is the paper's bit for bit; with the cubic on, the free car's first
mode hardens with amplitude as a Duffing oscillator's backbone predicts; with friction
on, a free decay loses a fixed amplitude per cycle, stops, and the energy it loses is
the friction's work.
"""

import numpy as np
import pytest

from twin.model import layout as L
from twin.model.car import CarModel
from twin.model.linear import linearize
from twin.sim.stepper import Stepper
from twin.tower.effects import set_bearing_effects

NO_DAMPING = {"bearing.d_Nms_per_rad": [0.0, 0.0, 0.0], "guide.d_Ns_per_m": 0.0,
              "propulsion.d_z_Ns_per_m": 0.0}
K3, Q_REF = 0.3, 5e-4  # the scenario file's strength
CUBIC = {"stiffness_nonlinearity": {"cubic_ratio": [K3, 0.0, K3], "reference_rad": Q_REF}}
T_C, W = 5.0, 1e-4
FRICTION = {"friction": {"torque_Nm": [T_C] * 3, "smoothing_rad_s": W}}
ZERO = {"stiffness_nonlinearity": {"cubic_ratio": [0.0] * 3, "reference_rad": Q_REF},
        "friction": {"torque_Nm": [0.0] * 3, "smoothing_rad_s": W}}
DT = 1e-4


def with_effects(params, effects, variant="free"):
    model = CarModel(params, variant)
    set_bearing_effects(model.P, effects)
    return model


@pytest.fixture(scope="module")
def undamped(params):
    """The free car without dampers, and its first mode (4.7 Hz, alpha_b with gamma_b):
    shape, modal stiffness and linear frequency."""
    p = params.replace(**NO_DAMPING)
    lin = linearize(CarModel(p, "free"))
    mode = lin.modes()[0]
    return p, mode.shape, mode.shape @ lin.K @ mode.shape, mode.f_hz


def free_decay(model, shape, amplitude, T_s):
    """Release the car from its equilibrium displaced by ``amplitude`` times the mode
    shape (alpha_b moves by ``amplitude``); RK4 at 10 kHz. Returns (x_eq, x0, Y, X)."""
    x_eq = model.equilibrium()
    x0 = x_eq.copy()
    x0[:9] += amplitude * shape
    n = int(round(T_s / DT))
    Y, XX = Stepper(model, DT, x0=x0).run(model.input_sequence(n), states=True)
    return x_eq, x0, Y, XX[:, :18]


def crossing_frequency(sig):
    """Mean frequency from the interpolated zero crossings of ``sig`` (sampled at DT)."""
    idx = np.flatnonzero(np.sign(sig[:-1]) != np.sign(sig[1:]))
    tc = (idx + sig[idx] / (sig[idx] - sig[idx + 1])) * DT
    return (len(tc) - 1) / 2 / (tc[-1] - tc[0])


def energy(model, x):
    y = model.evaluate(x)[1]
    return y[L.Y_E_KIN] + y[L.Y_E_POT]


# ---- zero strength: the paper's model ------------------------------------------------
def test_zero_strength_is_bit_identical(params):
    """Both effects at zero strength: x', every output and a 0.3 s run of the stepper are
    bit-identical to the plain CarModel's on the same inputs (free and twin variants),
    and the plain model's effect parameters are zero."""
    rng = np.random.default_rng(11)
    for variant in ("free", "twin"):
        plain, zero = CarModel(params, variant), with_effects(params, ZERO, variant)
        assert np.all(plain.P[L.P_C3:L.N_P] == 0.0)
        for _ in range(10):
            x = rng.normal(0.0, 1e-3, plain.nx)
            U = plain.inputs(f_N=rng.normal(0, 200, 2), travel_acc_m_s2=0.3,
                             sledge_q=rng.normal(0, 1e-4, 6),
                             sledge_qd=rng.normal(0, 1e-3, 6), rail_m=rng.normal(0, 1e-5, 6))
            for a, b in zip(plain.evaluate(x, U), zero.evaluate(x, U), strict=True):
                assert np.array_equal(a, b)
        n = 300
        U = plain.input_sequence(n, f_N=np.column_stack(
            [200 * np.sin(2 * np.pi * 9.5 * DT * 10 * np.arange(n)), np.zeros(n)]))
        runs = [Stepper(m, 1e-3).run(U, states=True) for m in (plain, zero)]
        assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])


def test_zero_strength_scenario_is_the_plain_tower():
    """Through a scenario: the emulator with both effects at zero strength reports
    exactly what the effect-free one does."""
    from twin.tower.emulator import Emulator
    from twin.tower.scenario import load_scenario

    plain = load_scenario()
    a, b = Emulator(plain.with_effects(ZERO)), Emulator(plain.with_effects({}))
    for _ in range(30):
        x, y = a.step_block(), b.step_block()
        assert np.array_equal(x.truth_cabin, y.truth_cabin)
        assert np.array_equal(x.truth_sledge, y.truth_sledge)


# ---- cubic stiffness -------------------------------------------------------------------
def test_cubic_torque_and_energy_are_the_equation(params):
    """At a bearing offset q (at rest) the generalized forces change by -c kappa q^3 on
    the bearing coordinates only, and the potential energy by c kappa q^4 / 4, with
    kappa = k3 / q_ref^2; softening (k3 < 0) flips the sign."""
    c = np.asarray(params["bearing.c_Nm_per_rad"])
    q = np.zeros(9)
    q[6:9] = [4e-4, -7e-4, 3e-4]
    for k3 in (K3, -K3):
        eff = {"stiffness_nonlinearity": {"cubic_ratio": [k3, 2 * k3, k3],
                                          "reference_rad": Q_REF}}
        plain, cubic = CarModel(params, "free"), with_effects(params, eff)
        kappa = np.array([k3, 2 * k3, k3]) / Q_REF ** 2
        dQ = cubic.generalized_forces(q) - plain.generalized_forces(q)
        assert np.allclose(dQ[6:9], -c * kappa * q[6:9] ** 3, rtol=1e-9, atol=0)
        assert np.all(dQ[:6] == 0.0)
        dE = (cubic.evaluate(cubic.state(q))[1][L.Y_E_POT]
              - plain.evaluate(plain.state(q))[1][L.Y_E_POT])
        assert dE == pytest.approx(np.sum(0.25 * c * kappa * q[6:9] ** 4), rel=1e-6)


def test_cubic_stiffness_at_a_static_offset(params):
    """Linearized about a static bearing offset q0, the stiffness is the tangent
    c (1 + 3 kappa q0^2): the first mode's frequency rises with the offset, and at the
    equilibrium (alpha_b = gamma_b = 0) it is the linear model's."""
    c = np.asarray(params["bearing.c_Nm_per_rad"])
    kappa = np.array([K3, 0.0, K3]) / Q_REF ** 2
    plain, cubic = CarModel(params, "free"), with_effects(params, CUBIC)
    lin0, lin_eq = linearize(plain), linearize(cubic)
    f0 = lin0.modes()[0].f_hz
    assert lin_eq.modes()[0].f_hz == pytest.approx(f0, rel=1e-9)
    freqs = [f0]
    for q0 in (2e-4, 4e-4, 6e-4):
        x = plain.equilibrium().copy()
        x[6:9] += [q0, 0.0, q0]
        lp, lc = linearize(plain, x_eq=x), linearize(cubic, x_eq=x)
        dK = np.diag(lc.K - lp.K)[6:9]
        assert np.allclose(dK, 3 * c * kappa * x[6:9] ** 2, rtol=1e-5, atol=1e-3)
        freqs.append(lc.modes()[0].f_hz)
    assert np.all(np.diff(freqs) > 0)


@pytest.mark.slow
def test_cubic_free_decay_hardens_as_the_backbone_predicts(undamped):
    """Free, undamped decays along the first mode: at 1 urad the frequency is the linear
    mode's; with amplitude A it rises as the Duffing backbone of the mode,
    f / f_0 = sqrt(1 + (3/4) gamma A^2 / k_r) with gamma = sum_j c_j kappa_j phi_j^4
    (within 10 % of the shift, which is 1 to 3 % here), and it falls for a softening
    bearing. The energy output holds the cubic spring: E_kin + E_pot stays constant."""
    p, shape, k_r, f_lin = undamped
    c = np.asarray(p["bearing.c_Nm_per_rad"])
    for sign in (1.0, -1.0):
        eff = {"stiffness_nonlinearity": {"cubic_ratio": [sign * K3, 0.0, sign * K3],
                                          "reference_rad": Q_REF}}
        model = with_effects(p, eff)
        gamma = np.sum(c * model.P[L.P_C3:L.P_C3 + 3] * shape[6:9] ** 4)
        x_eq, _, _, X = free_decay(model, shape, 1e-6, 2.0)
        assert crossing_frequency(X[:, 6] - x_eq[6]) == pytest.approx(f_lin, rel=1e-6)
        shifts = []
        for A in (1e-4, 2e-4, 3e-4):
            x_eq, x0, Y, X = free_decay(model, shape, A, 2.0)
            shift = crossing_frequency(X[:, 6] - x_eq[6]) / f_lin - 1
            predicted = np.sqrt(1 + 0.75 * gamma * A * A / k_r) - 1
            assert np.sign(shift) == sign
            assert shift == pytest.approx(predicted, rel=0.1), (A, shift, predicted)
            shifts.append(abs(shift))
            E = Y[:, L.Y_E_KIN] + Y[:, L.Y_E_POT]
            E0, E_eq = energy(model, x0), energy(model, x_eq)
            assert np.max(np.abs(E - E0)) < 1e-6 * (E0 - E_eq)
        assert shifts[0] < shifts[1] < shifts[2]


# ---- Coulomb friction ------------------------------------------------------------------
def test_friction_free_decay_is_linear_stops_and_loses_the_friction_work(undamped):
    """Free decay of the undamped car with bearing friction from 0.2 mrad along the first
    mode: the energy lost equals the friction's work sum_j int T_c tanh(q_j'/w) q_j' dt
    (to 1e-6); the amplitude drops by the same step every cycle, the Coulomb step
    4 T_c sum_j |phi_j| / k_r of the mode (within 10 %), not by the same ratio as a
    viscous damper would, and the car stops after about A / step cycles."""
    p, shape, k_r, f_lin = undamped
    model = with_effects(p, FRICTION)
    A = 2e-4
    x_eq, x0, Y, X = free_decay(model, shape, A, 3.0)
    E = np.r_[energy(model, x0), Y[:, L.Y_E_KIN] + Y[:, L.Y_E_POT]]
    E_osc = E[0] - energy(model, x_eq)
    qd = np.vstack([x0[15:18], X[:, 15:18]])
    power = np.sum(T_C * np.tanh(qd / W) * qd, axis=1)
    work = np.r_[0.0, np.cumsum(0.5 * (power[1:] + power[:-1]) * DT)]
    assert E[0] - E[-1] > 0.95 * E_osc
    assert np.max(np.abs((E[0] - E) - work)) < 1e-6 * E_osc

    a = X[:, 6] - x_eq[6]
    peaks = np.flatnonzero((a[1:-1] > a[:-2]) & (a[1:-1] >= a[2:]) & (a[1:-1] > 0)) + 1
    peaks = peaks[a[peaks] > 0.1 * A]
    drops = -np.diff(a[peaks])
    step = 4 * T_C * np.sum(np.abs(shape[6:9])) / k_r
    assert len(drops) >= 6
    assert np.median(drops) == pytest.approx(step, rel=0.1)
    first, last = drops[:3].mean(), drops[-3:].mean()
    assert last / first == pytest.approx(1.0, abs=0.15)          # linear ...
    assert a[peaks[-1]] / a[peaks[0]] < 0.4                       # ... over a large drop
    n_stop = A / step
    t_stop = n_stop / f_lin
    late = np.abs(a[int((t_stop + 0.5) / DT):])
    assert late.max() < 0.03 * A                                  # it has stopped
