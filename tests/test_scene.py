"""The 3D view: its geometry against the model (eq. 1), the deflection scale, and the
scene on a real viser server (nodes move, playback, force arrows, residual colour)."""

import time

import numpy as np
import pytest

from twin.errors import InputError
from twin.live.car import TwinOutput
from twin.model import layout as L
from twin.model.layout import rpy_matrix
from twin.procs import free_port, wait_for
from twin.server.scene_geometry import (
    ACTUATORS,
    SceneGeometry,
    ScenePose,
    SceneTrack,
    check_scene_config,
    load_scene_config,
    pose_from_output,
    quaternion_wxyz,
)


@pytest.fixture(scope="module")
def scene_cfg():
    # the tests measure drawn offsets from rest; the shipped default scales about the sag
    return {**load_scene_config(), "deflection_about": "rest"}


@pytest.fixture(scope="module")
def geometry(params, scene_cfg):
    return SceneGeometry(params, scene_cfg)


@pytest.fixture(scope="module")
def equilibrium_q(twin_model):
    return twin_model.equilibrium()[:3]


@pytest.fixture
def server():
    import viser

    srv = viser.ViserServer(host="127.0.0.1", port=free_port(), verbose=False)
    yield srv
    srv.stop()


@pytest.fixture
def scene(server, params, scene_cfg):
    from twin.server.scene import CarScene

    sc = CarScene(server, params, scene_cfg, car_label="multi/rottweil/car1")
    yield sc
    sc.close()


def rail_gap_m(drawing, i):
    return np.linalg.norm(drawing.points[f"Se{i}"] - drawing.points[f"Se{i}_rail"])


# ---- geometry -----------------------------------------------------------------------
def test_equilibrium_at_scale_1_holds_S_e_on_its_rail_point(geometry, equilibrium_q,
                                                             twin_model):
    """Closing condition (eq. 1): the chain drawn with the model's actuator coordinates
    ends on the rail point, and the strokes are the model's."""
    assert abs(equilibrium_q[1]) > 1e-4  # gravity deflects it: not the trivial rest pose
    drawing = geometry.car(np.zeros(6), equilibrium_q, 1.0)
    for i in ACTUATORS:
        assert rail_gap_m(drawing, i) < 1e-9
    Y = twin_model.evaluate(twin_model.state(equilibrium_q))[1]
    np.testing.assert_allclose(drawing.stroke_m, Y[L.Y_STROKE:L.Y_STROKE + 2], atol=1e-15)
    assert np.all(np.abs(drawing.stroke_m) > 1e-4)  # the actuators did slide


@pytest.mark.parametrize("scale", [1.0, 200.0])
def test_drawn_chain_closes_at_any_pose_and_scale(geometry, scale):
    sledge_q = [2e-4, -1e-4, 5e-5, 3e-4, -2e-4, 1e-4]
    frame_q = [4e-4, -6e-4, 5e-4]
    drawing = geometry.car(sledge_q, frame_q, scale)
    assert drawing.scale == scale
    for i in ACTUATORS:
        assert rail_gap_m(drawing, i) < 1e-9


def test_rest_pose_puts_every_point_where_params_says(geometry, params):
    drawing = geometry.car(np.zeros(6), np.zeros(3), 200.0)
    pts = params.points
    for name, key in [("P0", "P0_O"), ("Su", "Su_O"), ("Bs", "Bs_O"), ("Be1", "Be1_O"),
                      ("Be2", "Be2_O"), ("Se1", "Se1_O"), ("Se2", "Se2_O")]:
        np.testing.assert_allclose(drawing.points[name], pts[key], atol=1e-12, err_msg=name)
    np.testing.assert_allclose(drawing.sledge.position_m, pts["Cs_O"], atol=1e-15)
    # docs/model.md: S_e1 = O + [0.171, -0.499, -1.430] at rest, P0 = B_s + [0.915, 0, -0.900]
    np.testing.assert_allclose(drawing.points["Se1"], [0.171, -0.499, -1.430], atol=1e-12)
    np.testing.assert_allclose(drawing.points["P0"] - pts["Bs_O"], [0.915, 0, -0.900],
                               atol=1e-12)


def test_P0_at_equilibrium_moves_as_the_models_P0_jacobian(geometry, equilibrium_q,
                                                            twin_model, params):
    """At scale 1 P0 is Params' point carried by the frame's sag about B_s (|beta_b| times
    its lever, about 1 mm), and its derivative by the frame coordinates is the model's
    own velocity Jacobian of P0 (eq. 4's output point)."""
    p0 = geometry.car(np.zeros(6), equilibrium_q, 1.0).points["P0"]
    lever = np.linalg.norm(params.points["Bs_to_P0"])
    assert np.linalg.norm(p0 - params.points["P0_O"]) == pytest.approx(
        abs(equilibrium_q[1]) * lever, rel=1e-3)
    assert p0[2] < params.points["P0_O"][2]  # the cabin sags nose down under its weight
    J = twin_model.output_acceleration_jacobian(twin_model.state(equilibrium_q), "P0")
    h = 1e-7
    for k in range(3):
        dq = np.zeros(3)
        dq[k] = h
        plus = geometry.car(np.zeros(6), equilibrium_q + dq, 1.0).points["P0"]
        minus = geometry.car(np.zeros(6), equilibrium_q - dq, 1.0).points["P0"]
        np.testing.assert_allclose((plus - minus) / (2 * h), J[:, k], atol=1e-7)


def test_deflection_scale_multiplies_displacements(geometry, params):
    """A 0.1 mm sledge offset drawn at scale 200 is 20 mm; the frame rides along."""
    rest = geometry.car(np.zeros(6), np.zeros(3), 200.0)
    drawn = geometry.car([1e-4, 0, 0, 0, 0, 0], np.zeros(3), 200.0)
    np.testing.assert_allclose(drawn.sledge.position_m - rest.sledge.position_m,
                               [0.02, 0, 0], atol=1e-12)
    np.testing.assert_allclose(drawn.points["P0"] - rest.points["P0"], [0.02, 0, 0],
                               atol=1e-12)
    true = geometry.car([1e-4, 0, 0, 0, 0, 0], np.zeros(3), 1.0)
    np.testing.assert_allclose(true.sledge.position_m - rest.sledge.position_m,
                               [1e-4, 0, 0], atol=1e-15)
    # rotations: the frame's Cardan angles are scaled, about the bearing B_s
    tilted = geometry.car(np.zeros(6), [0, 1e-4, 0], 200.0)
    np.testing.assert_allclose(tilted.frame.rotation, rpy_matrix([0, 0.02, 0]), atol=1e-15)
    np.testing.assert_allclose(tilted.frame.position_m, params.points["Bs_O"], atol=1e-15)


def test_deflection_about_equilibrium_draws_the_equilibrium_unscaled(geometry, equilibrium_q):
    drawing = geometry.car(np.zeros(6), equilibrium_q, 200.0, about="equilibrium")
    np.testing.assert_allclose(drawing.frame.rotation, rpy_matrix(equilibrium_q), atol=1e-12)
    about_rest = geometry.car(np.zeros(6), equilibrium_q, 200.0, about="rest")
    np.testing.assert_allclose(about_rest.frame.rotation, rpy_matrix(200 * equilibrium_q),
                               atol=1e-12)


def test_large_deflection_lowers_the_drawn_scale_and_still_closes(geometry, scene_cfg):
    frame_q = np.array([0.0, 3e-3, 0.0])
    drawing = geometry.car(np.zeros(6), frame_q, 1000.0)
    assert drawing.scale == pytest.approx(scene_cfg["max_drawn_rotation_rad"] / 3e-3)
    for i in ACTUATORS:
        assert rail_gap_m(drawing, i) < 1e-9


def test_force_arrows_have_length_proportional_to_force(geometry, scene_cfg, params):
    drawing = geometry.car(np.zeros(6), np.zeros(3), 1.0)
    arrows = geometry.force_arrows(drawing, [400.0, -100.0])
    k = scene_cfg["force_arrow_m_per_N"]
    assert [a.length_m for a in arrows] == pytest.approx([400 * k, 100 * k])
    sign = params["actuator.force_sign"]
    # f > 0 pushes the frame to +x along the actuator's axis
    axis1 = drawing.active[0].rotation[:, 0]
    assert (arrows[0].end_m - arrows[0].start_m) @ axis1 * sign > 0
    assert (arrows[1].end_m - arrows[1].start_m) @ drawing.active[1].rotation[:, 0] * sign < 0


def test_residual_colour_scale(geometry, scene_cfg):
    stops = [tuple(c) for c in scene_cfg["residual_colormap_rgb"]]
    full = scene_cfg["residual_full_scale_mps2"]
    assert geometry.residual_color([0, 0, 0]) == stops[0]
    assert geometry.residual_color([0, 0, full]) == stops[-1]
    assert geometry.residual_color([10 * full, 0, 0]) == stops[-1]
    # the magnitude counts, not one axis
    assert geometry.residual_color([0.6 * full, 0.8 * full, 0]) == stops[-1]
    mid = geometry.residual_color([0.5 * full / (len(stops) - 1), 0, 0])
    expected = (np.array(stops[0]) + np.array(stops[1])) / 2
    assert np.abs(np.array(mid) - expected).max() <= 0.5


def test_shaft_features_run_down_as_the_car_travels_up(geometry, scene_cfg):
    def brackets(travel):
        return {b.name: b for b in geometry.shaft(travel) if "bracket" in b.name}

    low, high = brackets(10.0), brackets(10.3)
    moved = [high[n].pose.position_m[2] - low[n].pose.position_m[2] for n in low]
    # every bracket 0.3 m lower, but the one that wrapped round the pool to the top
    assert sum(abs(d + 0.3) < 1e-12 for d in moved) >= len(moved) - 2
    half = scene_cfg["shaft_view_height_m"] / 2
    for b in high.values():
        assert b.visible == (abs(b.pose.position_m[2]) <= half)
    # bracket heights are k * spacing - s: a shaft-fixed grid
    z = np.array([b.pose.position_m[2] for b in high.values()]) + 10.3
    spacing = scene_cfg["rail_bracket_spacing_m"]
    np.testing.assert_allclose(np.mod(z + spacing / 2, spacing) - spacing / 2, 0, atol=1e-9)
    # the guide rails pass through the S_e rail points
    rails = {b.name: b for b in geometry.shaft(0.0) if b.style == "rail"}
    for i in ACTUATORS:
        np.testing.assert_allclose(rails[f"shaft/rail{i}"].pose.position_m[:2],
                                   geometry.points[f"Se{i}_O"][:2], atol=1e-15)


def test_quaternion_matches_rotation():
    rng = np.random.default_rng(3)
    for angles in rng.uniform(-3, 3, (200, 3)):
        R = rpy_matrix(angles)
        w, x, y, z = quaternion_wxyz(R)
        R2 = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                       [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                       [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])
        np.testing.assert_allclose(R2, R, atol=1e-12)


def test_scene_config_is_checked(scene_cfg):
    from twin.server.config import load_config

    raw = load_config()["scene"]  # the server's loader checks it with our function
    assert check_scene_config(raw) == load_scene_config()
    assert check_scene_config(scene_cfg) == scene_cfg
    with pytest.raises(InputError, match="unknown key 'scene.cabin_colour'"):
        check_scene_config({**raw, "cabin_colour": [1, 2, 3]})
    with pytest.raises(InputError, match="missing key 'scene.update_hz'"):
        check_scene_config({k: v for k, v in raw.items() if k != "update_hz"})
    with pytest.raises(InputError, match="scene.color_frame_rgb"):
        check_scene_config({**raw, "color_frame_rgb": [0, 0, 300]})
    with pytest.raises(InputError, match="scene.deflection_about"):
        check_scene_config({**raw, "deflection_about": "sag"})


def test_every_scene_number_is_marked_chosen():
    """Each key of [scene] carries "chosen" in its comment or the comment block above."""
    from twin.params import config_dir

    lines = (config_dir() / "server.toml").read_text().splitlines()
    start = lines.index("[scene]")
    block_chosen = False
    for line in lines[start + 1:]:
        stripped = line.strip()
        if stripped.startswith("["):
            break
        if not stripped:
            block_chosen = False
        elif stripped.startswith("#"):
            block_chosen = block_chosen or "chosen" in stripped
        else:
            key = stripped.split("=")[0].strip()
            assert block_chosen or "chosen" in line, f"scene.{key} is not marked chosen"


def test_pose_from_twin_output():
    n = 10
    residual = np.zeros((n, 6))
    residual[:, 0] = 0.02 * (-1) ** np.arange(n)  # RMS 0.02 although the mean is 0
    out = TwinOutput(t0_ns=5_000_000_000, dt_ns=1_000_000, predicted=np.zeros((n, 6)),
                     residual=residual, measured=np.zeros((n, 6)),
                     x_end=np.array([1e-4, 2e-4, 3e-4, 9.0, 9.0, 9.0]),
                     sledge_q_end=np.arange(6) * 1e-5, forces_end_N=np.array([10.0, -5.0]),
                     stroke_end_m=np.zeros(2), travel_end=np.array([3.0, 1.5, 0.2]))
    pose = pose_from_output(out, travel_m=12.5)
    assert pose.t_s == pytest.approx(5.009)
    assert pose.travel_m == 12.5
    np.testing.assert_array_equal(pose.frame_q, [1e-4, 2e-4, 3e-4])
    np.testing.assert_array_equal(pose.sledge_q, np.arange(6) * 1e-5)
    np.testing.assert_array_equal(pose.forces_N, [10.0, -5.0])
    np.testing.assert_allclose(pose.residual_mps2, [0.02, 0, 0])
    assert ScenePose.from_output(out, 12.5).t_s == pose.t_s
    assert pose_from_output(out).travel_m == 3.0  # the batch's own travel position


def test_bad_poses_and_tracks_are_input_errors():
    with pytest.raises(InputError, match="frame_q"):
        ScenePose(frame_q=[0.0, np.nan, 0.0])
    with pytest.raises(InputError, match="increasing"):
        make_track(5, t_s=[0, 1, 1, 2, 3])
    with pytest.raises(InputError, match="sledge_q"):
        SceneTrack(np.arange(3.0), np.zeros((3, 5)), np.zeros((3, 3)), np.zeros((3, 2)),
                   np.zeros((3, 3)), np.zeros(3))


# ---- the scene on a viser server -------------------------------------------------------
def make_track(n, t_s=None):
    t = np.arange(n) * 0.01 + 100.0 if t_s is None else np.asarray(t_s, dtype=float)
    sledge = np.zeros((n, 6))
    sledge[:, 1] = np.linspace(0, 2e-4, n)  # y_s ramps
    frame = np.zeros((n, 3))
    frame[:, 0] = np.linspace(0, 5e-4, n)
    forces = np.column_stack([np.linspace(-200, 200, n), np.full(n, 50.0)])
    return SceneTrack(t, sledge, frame, forces, np.zeros((n, 3)), np.linspace(0, 3, n))


def test_scene_builds_every_part_with_a_camera_on_the_car(scene, server, scene_cfg):
    for name in ["car/sledge", "car/cabin", "car/frame/post", "car/frame/fork1",
                 "car/frame/hanger2", "car/actuator1/passive", "car/actuator1/active",
                 "car/actuator2/passive", "car/actuator2/active", "car/actuator1/force",
                 "car/imu_cabin", "car/imu_sledge", "car/actuator1/rollers",
                 "shaft/rail_points/rail2", "shaft/rail1", "shaft/rail2", "shaft/back_wall",
                 "shaft/side_wall", "shaft/landing0", "car/label"]:
        assert name in scene.nodes, name
        assert server.scene._handle_from_node_name[f"/{name}"] is scene.nodes[name]
    # passive and active parts differ in colour
    assert tuple(scene.nodes["car/actuator1/passive"].color) != \
        tuple(scene.nodes["car/actuator1/active"].color)
    camera = server.initial_camera
    np.testing.assert_allclose(camera.position, scene_cfg["camera_position_m"])
    np.testing.assert_allclose(camera.up, [0, 0, 1])
    # the whole car is inside the default 75 degree view of that camera
    view = np.asarray(camera.look_at) - camera.position
    view /= np.linalg.norm(view)
    half_fov = camera.fov / 2
    for box in scene.drawing.boxes:
        corners = [box.pose.point(np.array(s) * box.size_m / 2)
                   for s in np.array(np.meshgrid([-1, 1], [-1, 1], [-1, 1])).T.reshape(-1, 3)]
        for c in corners:
            ray = (c - camera.position) / np.linalg.norm(c - camera.position)
            assert np.arccos(ray @ view) < half_fov, box.name
    assert scene.gui_label.value == "multi/rottweil/car1"


def test_show_moves_the_nodes(scene, geometry, scene_cfg):
    scale = scene_cfg["deflection_scale"]
    assert scene.gui_scale.value == scale
    sledge = np.array(scene.nodes["car/sledge"].position)
    cabin_q = np.array(scene.nodes["car/cabin"].wxyz)
    active = np.array(scene.nodes["car/actuator1/active"].position)
    landing = np.array(scene.nodes["shaft/landing1"].position)
    pose = ScenePose(t_s=1.0, travel_m=0.5, sledge_q=[0, 1e-4, 0, 0, 0, 0],
                     frame_q=[5e-4, 0, 0])
    assert scene.show(pose)
    np.testing.assert_allclose(np.array(scene.nodes["car/sledge"].position) - sledge,
                               [0, scale * 1e-4, 0], atol=1e-9)
    assert not np.allclose(scene.nodes["car/cabin"].wxyz, cabin_q, atol=1e-3)
    np.testing.assert_allclose(scene.nodes["car/cabin"].wxyz,
                               geometry.car(pose.sledge_q, pose.frame_q, scale).frame.wxyz,
                               atol=1e-12)
    assert np.linalg.norm(np.array(scene.nodes["car/actuator1/active"].position) - active) > 1e-3
    np.testing.assert_allclose(np.array(scene.nodes["shaft/landing1"].position) - landing,
                               [0, 0, -0.5], atol=1e-9)
    assert scene.pose is pose

    # a pose right after is not dropped: the ticker draws the newest within 1 / update_hz
    later = ScenePose(t_s=1.01, sledge_q=[0, -1e-4, 0, 0, 0, 0])
    scene.show(ScenePose(t_s=1.005))
    scene.show(later)
    wait_for(lambda: scene.pose is later, 3.0, "the later pose shown", poll_s=0.01)
    assert scene.nodes["car/sledge"].position[1] == pytest.approx(-scale * 1e-4)

    # the slider changes the drawn scale, and so does the API's setter (clipped)
    scene.gui_scale.value = 1.0
    assert scene.nodes["car/sledge"].position[1] == pytest.approx(-1e-4, abs=1e-9)
    assert scene.set_deflection_scale(50.0) == 50.0
    assert scene.nodes["car/sledge"].position[1] == pytest.approx(-50e-4, abs=1e-9)
    assert scene.set_deflection_scale(1e9) == scene_cfg["deflection_scale_max"]
    with pytest.raises(InputError):
        scene.set_deflection_scale(-1.0)


def test_force_arrow_nodes_follow_the_force(scene, scene_cfg):
    k = scene_cfg["force_arrow_m_per_N"]
    scene.show(ScenePose(forces_N=[300.0, -150.0]), force=True)
    arrow1, arrow2 = scene.nodes["car/actuator1/force"], scene.nodes["car/actuator2/force"]
    lengths = [np.linalg.norm(a.points[0, 1] - a.points[0, 0]) for a in (arrow1, arrow2)]
    assert lengths == pytest.approx([300 * k, 150 * k], rel=1e-6)
    assert arrow1.visible and arrow2.visible
    assert tuple(arrow1.colors) == tuple(scene_cfg["color_force_positive_rgb"])
    assert tuple(arrow2.colors) == tuple(scene_cfg["color_force_negative_rgb"])
    x_axis = scene.drawing.active[0].rotation[:, 0]
    assert (arrow1.points[0, 1] - arrow1.points[0, 0]) @ x_axis > 0
    scene.show(ScenePose(forces_N=[600.0, 0.0]), force=True)
    assert np.linalg.norm(arrow1.points[0, 1] - arrow1.points[0, 0]) == \
        pytest.approx(600 * k, rel=1e-6)
    assert not arrow2.visible  # no force, no arrow


def test_cabin_colour_shows_the_residual(scene, geometry, scene_cfg):
    full = scene_cfg["residual_full_scale_mps2"]
    scene.show(ScenePose(residual_mps2=[0, 0, 0]), force=True)
    quiet = tuple(scene.nodes["car/cabin"].color)
    scene.show(ScenePose(residual_mps2=[0, 2 * full, 0]), force=True)
    loud = tuple(scene.nodes["car/cabin"].color)
    assert quiet == tuple(scene_cfg["residual_colormap_rgb"][0])
    assert loud == tuple(scene_cfg["residual_colormap_rgb"][-1])


def test_playback_steps_to_the_time_slider_sample(scene, geometry, scene_cfg):
    track = make_track(60)
    live = ScenePose(t_s=7.0, sledge_q=[0, 0, 1e-4, 0, 0, 0])
    scene.show(live, force=True)
    scene.load_track(track)
    assert scene.mode == "playback" and scene.gui_mode.value == "playback"
    assert scene.gui_time.max == pytest.approx(track.t_s[-1] - track.t_s[0])
    assert scene.pose.t_s == track.t_s[0]
    scale = scene_cfg["deflection_scale"]
    for k in (7, 33, 59):
        scene.gui_time.value = float(track.t_s[k] - track.t_s[0])
        assert scene.pose.t_s == track.t_s[k]
        expected = geometry.car(track.sledge_q[k], track.frame_q[k], scale)
        np.testing.assert_allclose(scene.nodes["car/sledge"].position,
                                   expected.sledge.position_m, atol=1e-9)
        np.testing.assert_allclose(scene.nodes["car/cabin"].wxyz, expected.frame.wxyz,
                                   atol=1e-9)
        arrow = scene.nodes["car/actuator1/force"]
        assert np.linalg.norm(arrow.points[0, 1] - arrow.points[0, 0]) == pytest.approx(
            abs(track.forces_N[k, 0]) * scene_cfg["force_arrow_m_per_N"], rel=1e-5)
    # between two samples: the nearer one
    scene.gui_time.value = float(track.t_s[12] - track.t_s[0] + 0.004)
    assert scene.pose.t_s == track.t_s[12]
    # live poses do not disturb playback; going live shows the newest
    assert not scene.show(ScenePose(t_s=8.0))
    assert scene.pose.t_s == track.t_s[12]
    scene.gui_mode.value = "live"
    assert scene.mode == "live" and scene.pose.t_s == 8.0


def test_play_button_advances_the_time(scene):
    track = make_track(200)  # 2 s
    scene.load_track(track)
    assert scene.gui_speed.value == "1x"
    scene.gui_play.value = True  # a click
    assert scene.playing and scene.gui_play.label == "Pause"
    wait_for(lambda: scene.gui_time.value > 0.1, 3.0, "the time slider moving", poll_s=0.01)
    scene.gui_play.value = True
    assert not scene.playing and scene.gui_play.label == "Play"
    time.sleep(3 * scene.update_period_s)
    t = scene.gui_time.value
    assert scene.pose.t_s == track.t_s[track.index_at(track.t_s[0] + t)]
    time.sleep(3 * scene.update_period_s)
    assert scene.gui_time.value == t  # paused


def test_playback_without_track_stays_live(scene):
    scene.gui_mode.value = "playback"
    assert scene.mode == "live" and scene.gui_mode.value == "live"
    with pytest.raises(InputError, match="no recording"):
        scene.mode = "playback"


def test_set_params_redraws_with_the_new_bodies(scene, params):
    heavier = params.replace(**{"bodies.sledge.inertia_kgm2": [200.0, 170.0, 40.0]})
    before = tuple(scene.nodes["car/sledge"].dimensions)
    scene.set_params(heavier)
    assert tuple(scene.nodes["car/sledge"].dimensions) != before
    assert scene.params is heavier
    for i in ACTUATORS:
        assert rail_gap_m(scene.drawing, i) < 1e-9


def test_the_driver_draws_only_while_a_browser_sees_the_view(server, params, scene_cfg,
                                                              equilibrium_q):
    """The scene driver on a real viser server: no pose is drawn while no client is
    connected (``get_clients`` is the one thing replaced: a viser client here would be a
    browser), the newest one within a few periods once one is."""
    from types import SimpleNamespace

    from twin.server.live_hub import CarPose
    from twin.server.scene_driver import SceneDriver

    poses = iter(range(1, 10**6))
    buf = SimpleNamespace(car="rottweil/car1", pose=None)

    def new_pose():
        buf.pose = CarPose(float(next(poses)), np.r_[equilibrium_q, np.zeros(3)], np.zeros(6),
                           np.zeros(2), np.zeros(2), np.zeros(3), np.zeros(3))

    hub = SimpleNamespace(cars={"multi/rottweil/car1": buf}, car=lambda name: buf)
    state = SimpleNamespace(hub=hub, params=SimpleNamespace(params=params,
                                                            on_change=lambda fn: None),
                            token="t", deflection_scale=1.0, scene_car=None)
    viewers: dict = {}
    server.get_clients = lambda: dict(viewers)
    driver = SceneDriver(server, state, {**scene_cfg, "update_hz": 50.0})
    drawn = []
    original = driver.scene.show
    driver.scene.show = lambda pose, **kw: (drawn.append(pose.t_s), original(pose, **kw))[1]
    try:
        new_pose()
        time.sleep(0.3)  # 15 periods
        assert drawn == []
        viewers[0] = object()
        deadline = time.monotonic() + 5
        while not drawn and time.monotonic() < deadline:
            time.sleep(0.02)
        assert drawn == [buf.pose.t_s]
    finally:
        driver.close()
