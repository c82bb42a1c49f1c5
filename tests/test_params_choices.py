"""Every value the paper does not give is marked "chosen" in the file and guarded here.

The first test parses the text of config/multi_rottweil.toml: each key whose
params.SCHEMA source is "chosen" must carry a comment containing "chosen", on its own
line or in the comment block above it (a block may cover several consecutive chosen
keys). The others check the physical consequences each choice was made for.
"""

import re
import tomllib

import numpy as np
import pytest

from twin.model import layout as L
from twin.model.car import CarModel
from twin.model.linear import linearize
from twin.params import SCHEMA, default_params_path

TEXT = default_params_path().read_text()
RAW = tomllib.loads(TEXT)


def comments_for_keys(text):
    """{flat key: (own-line comment, comment lines above it back to the previous
    key that is not a chosen one or the section header)}"""
    section, above, out = "", [], {}
    for line in text.splitlines():
        s = line.strip()
        if s.startswith("["):
            section, above = s.strip("[]") + ".", []
        elif s.startswith("#"):
            above.append(s)
        elif "=" in s:
            key = section + s.split("=", 1)[0].strip()
            inline = s.split("#", 1)[1] if "#" in s else ""
            out[key] = (inline, list(above))
            if SCHEMA.get(key) is None or SCHEMA[key].source != "chosen":
                above = []
    return out


def test_every_chosen_key_is_marked_chosen():
    found = comments_for_keys(TEXT)
    chosen = [k for k, s in SCHEMA.items() if s.source == "chosen"]
    assert len(chosen) >= 15
    unmarked = [k for k in chosen if k not in found
                or not ("chosen" in found[k][0].lower()
                        or any("chosen" in c.lower() for c in found[k][1]))]
    assert not unmarked, f"chosen values without a 'chosen' comment: {unmarked}"


def test_marker_check_can_fail():
    """Negative control: removing the comments makes the check above report the keys."""
    stripped = re.sub(r"#.*", "", TEXT)
    found = comments_for_keys(stripped)
    assert not any("chosen" in found[k][0] or found[k][1] for k in found)


def test_actuators_hang_below_cabin_floor():
    """signs.Bs_to_Be_z: z of B_e is below z of P_0 (the actuators hang under the forks)."""
    g = RAW["geometry"]
    z_be = g["O_to_Bs_m"][2] + RAW["signs"]["Bs_to_Be_z"] * g["Bs_to_Be_m"][2]
    z_p0 = g["O_to_Bs_m"][2] + g["Bs_to_Cbc_m"][2] - g["P0_to_Cbc_m"][2]
    assert z_p0 == pytest.approx(-0.900)
    assert z_be < z_p0


def test_actuator_one_at_negative_y(params, twin_linear):
    """signs.actuator_side_y: actuator 1 at -y; so a positive f1 yaws the frame to
    +gamma (push to +x at -y) and f2 to -gamma."""
    assert RAW["signs"]["actuator_side_y"] == [-1, 1]
    assert params.points["Be1_O"][1] < 0 < params.points["Be2_O"][1]
    assert twin_linear.B[2, 0] > 0 > twin_linear.B[2, 1]


def test_rail_point_at_rest(params, twin_model):
    """S_e1 at rest is [0.171, -0.499, -1.430] m (docs/model.md), and at rest (q = 0, sledge
    at its nominal pose) the model's actuators are undeflected: l = beta = gamma = 0."""
    np.testing.assert_allclose(params.points["Se1_O"], [0.171, -0.499, -1.430], atol=1e-12)
    _, y = twin_model.evaluate(twin_model.state())
    np.testing.assert_allclose(y[L.Y_STROKE:L.Y_STROKE + 2], 0, atol=1e-14)
    np.testing.assert_allclose(y[L.Y_ACT_BETA:L.Y_ACT_GAMMA + 2], 0, atol=1e-14)


def test_closing_jacobian_well_conditioned(twin_model, params):
    """actuator.stroke_axis = x: the closing condition's Jacobian dS_e/d(l, beta, gamma)
    = [e_x, e_y x r, e_z x r] (r = B_e -> S_e) has levers of about 0.74 m and a
    condition number near 1; consequently the dependent coordinates change by moderate
    amounts per bearing rotation (finite differences of the model's outputs, entries
    below 3 m or rad per rad; the stroke follows the pitch with the z lever of B_e,
    about 1.3-1.4 m)."""
    for i in (1, 2):
        r = params.points[f"Be_to_Se{i}"]
        A = np.column_stack([[1.0, 0, 0], np.cross([0, 1.0, 0], r), np.cross([0, 0, 1.0], r)])
        s = np.linalg.svd(A, compute_uv=False)
        assert s[-1] > 0.7 and s[0] / s[-1] < 2.0, s
        lever_beta, lever_gamma = np.linalg.norm(A[:, 1]), np.linalg.norm(A[:, 2])
        assert lever_beta == pytest.approx(0.74, abs=0.02)
        assert lever_gamma == pytest.approx(0.74, abs=0.02)
    h = 1e-6

    def dep(qb):
        _, y = twin_model.evaluate(twin_model.state(qb))
        return np.r_[y[L.Y_STROKE:L.Y_STROKE + 2], y[L.Y_ACT_BETA:L.Y_ACT_GAMMA + 2]]

    Jd = np.column_stack([(dep(h * e) - dep(-h * e)) / (2 * h) for e in np.eye(3)])
    assert np.abs(Jd).max() < 3.0
    assert 1.0 < abs(Jd[0, 1]) < 1.6


def test_sledge_imu_near_upper_rollers(params):
    """imu.sledge.offset_from_Cs_m: S_u above C_s, within 0.2 m of the upper rollers."""
    su = np.asarray(params["imu.sledge.offset_from_Cs_m"])
    z_top = max(p[2] for p in params["guide.x_rollers_at_m"] + params["guide.y_rollers_at_m"])
    assert su[2] > 0 and abs(su[2] - z_top) < 0.2


def test_sledge_inertia_is_stated_cuboid(params):
    """bodies.sledge.inertia_kgm2 is that of the solid cuboid its comment states."""
    m = re.search(r"cuboid\s+([\d.]+)\s*x\s*([\d.]+)\s*x\s*([\d.]+)\s*m", TEXT)
    a, b, c = map(float, m.groups())
    mass = params["bodies.sledge.mass_kg"]
    expected = mass / 12 * np.array([b * b + c * c, a * a + c * c, a * a + b * b])
    np.testing.assert_allclose(params["bodies.sledge.inertia_kgm2"], expected, atol=0.01)
    # the x rollers sit at the corners of that cuboid's y-z face (inside it)
    for p in params["guide.x_rollers_at_m"]:
        assert abs(p[1]) <= b / 2 and abs(p[2]) <= c / 2


def test_guide_rollers_much_stiffer_than_bearing(free_model, twin_linear):
    """guide.k_N_per_m: very stiff rollers. In the free model, apart from the
    propulsion's z mode, the three lowest modes are the bearing modes (within 20 % of
    the twin's), and every mode of the sledge on its rollers lies above them."""
    twin_f = [m.f_hz for m in twin_linear.modes()]
    modes = linearize(free_model).modes()
    z_mode = [m for m in modes if np.argmax(np.abs(m.shape)) == 2]
    assert len(z_mode) == 1
    rest = [m for m in modes if m is not z_mode[0]]
    assert len(rest) == 8
    low = rest[:3]
    for m, f in zip(low, twin_f, strict=True):
        assert np.argmax(np.abs(m.shape)) >= 6  # bearing coordinates dominate
        assert m.f_hz == pytest.approx(f, rel=0.2)
    assert min(m.f_hz for m in rest[3:]) > 1.3 * max(twin_f)


def test_force_sign_pushes_frame_to_plus_x(twin_model, params):
    """actuator.force_sign: a static f1 > 0 moves P0 towards +x (nonlinear equilibrium,
    P0 position from the bearing rotation about B_s)."""
    from scipy.spatial.transform import Rotation

    r = np.asarray(params["geometry.Bs_to_Cbc_m"]) - np.asarray(params["geometry.P0_to_Cbc_m"])
    def p0(q):
        return Rotation.from_euler("XYZ", q[:3]).as_matrix() @ r
    q0 = twin_model.equilibrium()
    q1 = twin_model.equilibrium(twin_model.inputs(f_N=(500.0, 0.0)))
    q2 = twin_model.equilibrium(twin_model.inputs(f_N=(500.0, 500.0)))
    assert p0(q1)[0] - p0(q0)[0] > 1e-6
    assert p0(q2)[0] - p0(q0)[0] > p0(q1)[0] - p0(q0)[0]


def test_propulsion_holds_z(free_model, params):
    """propulsion.k_z_N_per_m with the weight fed forward: the free equilibrium sits at
    z_s ~ 0 (below 10 % of the sag m g / k_z that the spring alone would give)."""
    x = free_model.equilibrium()
    m_total = free_model.P[L.P_MASS_TOTAL]
    sag = m_total * params.g / params["propulsion.k_z_N_per_m"]
    assert abs(x[2]) < 0.1 * sag


def test_current_loop_faster_than_structure(params, free_model, twin_linear):
    """current_control.bandwidth_hz: well above the structural modes (10x the twin's,
    5x the free model's highest), and below a quarter of its loop rate."""
    bw = params["current_control.bandwidth_hz"]
    assert bw > 10 * max(m.f_hz for m in twin_linear.modes())
    assert bw > 5 * max(m.f_hz for m in linearize(free_model).modes())
    assert bw < params["current_control.loop_rate_hz"] / 4


def test_guide_and_imu_choices_consistent(params):
    """The free model has 4 x-acting and 2 y-acting rollers; the IMUs are mounted
    aligned (rpy 0) at P0, as the comments state."""
    assert len(params["guide.x_rollers_at_m"]) == 4
    assert len(params["guide.y_rollers_at_m"]) == 2
    assert params["imu.cabin.offset_from_P0_m"] == [0.0, 0.0, 0.0]
    assert params["imu.cabin.mount_rpy_rad"] == [0.0, 0.0, 0.0]
    assert params["actuator.stroke_axis"] == "x"
    z = CarModel(params, "twin")
    _, y = z.evaluate(z.equilibrium())
    # the aligned cabin IMU reads g on its z axis and g * tilt on x at the equilibrium
    assert y[L.Y_CABIN_F + 2] == pytest.approx(params.g, rel=1e-6)
