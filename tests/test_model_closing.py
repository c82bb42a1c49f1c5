"""The closing condition of the kinematic chain (paper eq. 1), checked independently.

The chain O -> C_s -> B_s -> B_e -> C_eu -> E_b -> E_s -> C_el -> S_e is rebuilt here with
numpy rotation matrices from the raw Table 1 entries of the parameter file (not from
``Params.points`` nor the model's packed arrays), and fed with the dependent coordinates
the model reports (l_i, beta_i, gamma_i). The guide-roller point S_ei must then sit on
its rail point, the rest position of S_ei, whatever the sledge and bearing do.
"""

import tomllib

import numpy as np
import pytest

from twin.model import layout as L
from twin.params import default_params_path
from twin.sim.batch import simulate_adaptive


def rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def ry(b):
    c, s = np.cos(b), np.sin(b)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def rz(g):
    c, s = np.cos(g), np.sin(g)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def cardan(a, b, c):
    return rx(a) @ ry(b) @ rz(c)


class Chain:
    """Forward kinematics from the raw file values (Table 1 offsets, [signs])."""

    def __init__(self, path=None):
        raw = tomllib.loads((path or default_params_path()).read_text())
        g, s = raw["geometry"], raw["signs"]
        a = np.asarray
        self.Cs0 = a(g["O_to_Cs_m"])
        self.Cs_to_Bs = -a(g["Bs_to_Cs_m"])
        self.Bs_to_P0 = a(g["Bs_to_Cbc_m"]) - a(g["P0_to_Cbc_m"])
        self.Be, self.Se_from_Es = [], []
        for side in s["actuator_side_y"]:
            be = a(g["Bs_to_Be_m"], float) * [1, side, s["Bs_to_Be_z"]]
            self.Be.append(be)
            se_cel = a(g["Se_to_Cel_m"], float) * [1, side, 1]
            # E_s -> C_el -> S_e
            self.Se_from_Es.append(-a(g["Cel_to_Es_m"]) - se_cel)
        # B_e -> C_eu -> E_b
        self.Be_to_Eb = -a(g["Ceu_to_Be_m"]) - a(g["Eb_to_Ceu_m"])

    def frames(self, sledge, qb):
        Rs = cardan(*sledge[3:6])
        Cs = self.Cs0 + np.asarray(sledge[:3])
        Bs = Cs + Rs @ self.Cs_to_Bs
        Rbc = Rs @ cardan(*qb)
        return Rs, Bs, Rbc

    def S_e(self, i, sledge, qb, l, beta, gamma):
        _, Bs, Rbc = self.frames(sledge, qb)
        Be = Bs + Rbc @ self.Be[i]
        Ract = Rbc @ ry(beta) @ rz(gamma)
        Es = Be + Ract @ (self.Be_to_Eb + np.array([l, 0.0, 0.0]))
        return Es + Ract @ self.Se_from_Es[i]

    def rail(self, i):
        return self.S_e(i, np.zeros(6), np.zeros(3), 0.0, 0.0, 0.0)

    def P0(self, sledge, qb):
        _, Bs, Rbc = self.frames(sledge, qb)
        return Bs + Rbc @ self.Bs_to_P0


CHAIN = Chain()


def split(model, x, U):
    """(sledge pose, bearing angles) of a state."""
    if model.free:
        return x[:6], x[6:9]
    return U[L.U_SQ:L.U_SQ + 6], x[:3]


def random_state(model, rng):
    n = model.n
    q = np.zeros(n)
    qd = rng.normal(0, 0.05, n)
    sledge = np.concatenate([rng.uniform(-2e-3, 2e-3, 3), rng.uniform(-2e-3, 2e-3, 3)])
    qb = rng.uniform(-1e-2, 1e-2, 3)
    if model.free:
        q[:6], q[6:] = sledge, qb
        U = model.inputs(f_N=rng.normal(0, 300, 2))
    else:
        q[:] = qb
        U = model.inputs(f_N=rng.normal(0, 300, 2), sledge_q=sledge,
                         sledge_qd=rng.normal(0, 0.01, 6), sledge_qdd=rng.normal(0, 0.1, 6))
    return model.state(q, qd), U


def test_rail_point_is_table1_reading():
    """S_e1 at rest is O + [0.171, -0.499, -1.430] m (docs/model.md); S_e2 its mirror in y."""
    np.testing.assert_allclose(CHAIN.rail(0), [0.171, -0.499, -1.430], atol=1e-12)
    np.testing.assert_allclose(CHAIN.rail(1), [0.171, 0.499, -1.430], atol=1e-12)


@pytest.mark.parametrize("variant", ["twin", "free"])
def test_closing_condition_position_level(variant, twin_model, free_model):
    """Eq. (1): with the model's l_i, beta_i, gamma_i, the independently chained S_ei
    lies on its rail point to 1e-12 m, over 200 random reachable states (sledge poses
    of a few mm / mrad, bearing angles up to 1e-2 rad)."""
    model = twin_model if variant == "twin" else free_model
    rng = np.random.default_rng(1)
    worst = 0.0
    for _ in range(200):
        x, U = random_state(model, rng)
        _, y = model.evaluate(x, U)
        sledge, qb = split(model, x, U)
        for i in range(2):
            S = CHAIN.S_e(i, sledge, qb, y[L.Y_STROKE + i], y[L.Y_ACT_BETA + i],
                          y[L.Y_ACT_GAMMA + i])
            worst = max(worst, np.max(np.abs(S - CHAIN.rail(i))))
    assert worst < 1e-12, f"S_e off its rail point by {worst:.3g} m"


def test_closing_condition_detects_a_wrong_coordinate(twin_model):
    """Negative control: a stroke off by 1 micrometre moves S_e by about that much, so
    the check above would see an error in l, beta or gamma."""
    rng = np.random.default_rng(2)
    x, U = random_state(twin_model, rng)
    _, y = twin_model.evaluate(x, U)
    sledge, qb = split(twin_model, x, U)
    S = CHAIN.S_e(0, sledge, qb, y[L.Y_STROKE] + 1e-6, y[L.Y_ACT_BETA], y[L.Y_ACT_GAMMA])
    assert np.linalg.norm(S - CHAIN.rail(0)) > 0.9e-6


def _trajectory(t):
    """A smooth made-up motion: bearing angles and sledge pose as sums of sines."""
    w = 2 * np.pi * np.array([3.1, 4.7, 6.3])
    A = np.array([4e-3, 3e-3, 5e-3])
    qb = A * np.sin(w * t + [0.1, 0.7, 1.3])
    qbd = A * w * np.cos(w * t + [0.1, 0.7, 1.3])
    ws = 2 * np.pi * np.array([1.3, 1.7, 0.9, 2.2, 1.1, 2.9])
    As = np.array([1e-3, 1e-3, 2e-3, 1e-3, 1e-3, 1e-3])
    s = As * np.sin(ws * t)
    sd = As * ws * np.cos(ws * t)
    sdd = -As * ws**2 * np.sin(ws * t)
    return qb, qbd, s, sd, sdd


def test_closing_condition_velocity_level(twin_model):
    """Velocity level: the stroke rate the model reports equals the time derivative of
    the stroke it reports (4th-order central differences, h = 1e-4 s) along a smooth
    prescribed motion of sledge and bearing."""
    h = 1e-4
    worst, scale = 0.0, 0.0
    for t in np.linspace(0.0, 1.0, 25):
        ls = []
        for k in (-2, -1, 0, 1, 2):
            qb, qbd, s, sd, sdd = _trajectory(t + k * h)
            x = twin_model.state(qb, qbd)
            _, y = twin_model.evaluate(x, twin_model.inputs(sledge_q=s, sledge_qd=sd,
                                                            sledge_qdd=sdd))
            ls.append(y[L.Y_STROKE:L.Y_STROKE + 2])
            if k == 0:
                rate = y[L.Y_STROKE_RATE:L.Y_STROKE_RATE + 2]
        ls = np.array(ls)
        fd = (ls[0] - 8 * ls[1] + 8 * ls[3] - ls[4]) / (12 * h)
        worst = max(worst, np.max(np.abs(fd - rate)))
        scale = max(scale, np.max(np.abs(rate)))
    assert scale > 1e-3  # the motion does move the strokes
    assert worst < 1e-8 * max(scale, 1.0), (worst, scale)


@pytest.mark.slow
def test_closing_condition_acceleration_level(free_model):
    """Acceleration level, along a trajectory the free model integrates itself: the
    independently chained S_ei stays on its rail (second differences of S_e vanish), and
    the model's a_P0 output is the second time derivative of the chained P0 position.
    Both need the dependent accelerations the closing condition gives (eq. 3)."""
    m = free_model
    x0 = m.equilibrium()
    x0[6:9] += [2e-3, -1e-3, 3e-3]
    x0[m.n + 2] += 1e-3
    h = 5e-4
    t = np.arange(0.0, 0.12 + h / 2, h)
    U = m.input_sequence(len(t), f_N=np.column_stack([200 * np.sin(2 * np.pi * 7 * t),
                                                      150 * np.cos(2 * np.pi * 5 * t)]))
    X, Y = simulate_adaptive(m, t, U, x0, rtol=1e-11, atol=1e-13)
    S = np.array([[CHAIN.S_e(i, x[:6], x[6:9], y[L.Y_STROKE + i], y[L.Y_ACT_BETA + i],
                             y[L.Y_ACT_GAMMA + i]) for i in range(2)]
                  for x, y in zip(X, Y, strict=True)])
    S_acc = (S[2:] - 2 * S[1:-1] + S[:-2]) / h**2
    assert np.max(np.abs(S_acc)) < 1e-6
    P = np.array([CHAIN.P0(x[:6], x[6:9]) for x in X])
    a_fd = (-P[4:] + 16 * P[3:-1] - 30 * P[2:-2] + 16 * P[1:-3] - P[:-4]) / (12 * h**2)
    a_model = Y[2:-2, L.Y_A_P0:L.Y_A_P0 + 3]
    scale = np.max(np.abs(a_model))
    assert scale > 0.05
    assert np.max(np.abs(a_fd - a_model)) < 1e-4 * scale
