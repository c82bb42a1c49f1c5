"""Geometry of the 3D view: where every part of the car and its shaft is drawn.

Plain numpy (no viser), so tests and notebooks can use it; :mod:`twin.server.scene`
puts the result on a viser server.

The drawing is in frame O (docs/model.md "Frames": x to the door, z up, translating with the
car's nominal travel position s): the car stays at the origin and the shaft's features
(rail brackets, landing marks) are drawn at their height minus s, so the car moves up
the shaft while the camera stays on it.

Deflections are exaggerated: every coordinate of the open chain is zero at rest
(undeflected, docs/model.md "Points"), and the drawn pose multiplies the sledge's six and the
frame's three coordinates by the deflection scale. The frame's may instead be scaled
about its static equilibrium under gravity (``deflection_about = "equilibrium"``): at
scale 200 the gravity sag alone (beta_b = 0.8 mrad) draws the cabin 9 degrees nose
down, which hides the vibration. The actuators' coordinates are not scaled
separately: the model itself solves the closing condition (eq. 1) at the drawn pose
(:meth:`twin.model.car.CarModel.evaluate`, outputs ``Y_STROKE``, ``Y_ACT_BETA``,
``Y_ACT_GAMMA``), so the drawn chain closes at every scale, and scale 1 is the true
pose. A drawn deflection is capped (``max_drawn_rotation_rad``, ``max_drawn_offset_m``)
by lowering the drawn scale: beyond, eq. 1 may have no solution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from twin.errors import InputError
from twin.model import layout as L
from twin.model.car import CarModel
from twin.model.layout import rpy_matrix
from twin.params import Params, config_dir
from twin.tomlconfig import (
    Choice,
    IncreasingPair,
    Kind,
    ListOf,
    Number,
    Rgb,
    Vector,
    is_finite_number,
    read_toml,
    section_table,
)

if TYPE_CHECKING:
    from twin.live.car import TwinOutput

ACTUATORS = (1, 2)
DEFLECTION_REFERENCES = ("rest", "equilibrium")

# ---- the [scene] section of config/server.toml ------------------------------------
# the kinds of twin.tomlconfig
NUMBER, POS, FRACTION = Number("any"), Number(), Number(high=1.0)
SIZE2, VEC3, RANGE = Vector(2, POS), Vector(3), IncreasingPair()
RGB = Rgb()
RGB_LIST = ListOf(RGB, min_len=2)
REFERENCE = Choice(DEFLECTION_REFERENCES)
POS_LIST = ListOf(POS, min_len=1)
SCENE_KEYS: dict[str, Kind] = {
    "deflection_scale": POS,
    "update_hz": POS,
    "deflection_scale_min": POS,
    "deflection_scale_max": POS,
    "deflection_scale_step": POS,
    "max_drawn_rotation_rad": POS,
    "max_drawn_offset_m": POS,
    "deflection_about": REFERENCE,
    "min_plate_thickness_m": POS,
    "cabin_size_m": VEC3,
    "cabin_opacity": FRACTION,
    "sledge_opacity": FRACTION,
    "frame_post_x_range_from_Bs_m": RANGE,
    "frame_post_top_from_Bs_m": NUMBER,
    "frame_fork_x_range_from_Bs_m": RANGE,
    "frame_fork_section_m": SIZE2,
    "frame_hanger_section_m": SIZE2,
    "roller_arm_section_m": POS,
    "bearing_marker_radius_m": POS,
    "imu_marker_radius_m": POS,
    "rail_point_radius_m": POS,
    "label_above_cabin_m": POS,
    "force_arrow_m_per_N": POS,
    "force_arrow_offset_m": VEC3,
    "force_arrow_shaft_radius_m": POS,
    "force_arrow_head_radius_m": POS,
    "force_arrow_head_length_m": POS,
    "residual_full_scale_mps2": POS,
    "residual_colormap_rgb": RGB_LIST,
    "shaft_view_height_m": POS,
    "rail_section_m": SIZE2,
    "rail_bracket_spacing_m": POS,
    "rail_bracket_section_m": SIZE2,
    "back_wall_x_m": NUMBER,
    "side_wall_y_m": POS,
    "shaft_depth_m": POS,
    "wall_thickness_m": POS,
    "landing_spacing_m": POS,
    "landing_mark_height_m": POS,
    "landing_mark_depth_m": POS,
    "color_sledge_rgb": RGB,
    "color_frame_rgb": RGB,
    "color_passive_rgb": RGB,
    "color_active_rgb": RGB,
    "color_bearing_rgb": RGB,
    "color_imu_cabin_rgb": RGB,
    "color_imu_sledge_rgb": RGB,
    "color_rail_point_rgb": RGB,
    "color_chain_point_rgb": RGB,
    "color_rail_rgb": RGB,
    "color_bracket_rgb": RGB,
    "color_wall_rgb": RGB,
    "color_landing_rgb": RGB,
    "color_force_positive_rgb": RGB,
    "color_force_negative_rgb": RGB,
    "camera_position_m": VEC3,
    "camera_look_at_m": VEC3,
    "playback_speeds": POS_LIST,
    "playback_speed": POS,
}


def check_scene_config(raw: dict, where: str = "[scene]") -> dict[str, Any]:
    """The ``[scene]`` table checked: every key of :data:`SCENE_KEYS` present, no other,
    each of its kind; InputError naming the key otherwise. Returns a new dict (vectors as
    lists, colours as tuples); checking it again gives the same."""
    table = section_table({"scene": raw}, "scene", SCENE_KEYS, where)
    cfg = {k: kind.check(table[k], f"{where}: key 'scene.{k}'")
           for k, kind in SCENE_KEYS.items()}
    if not cfg["deflection_scale_min"] <= cfg["deflection_scale"] <= cfg["deflection_scale_max"]:
        raise InputError(f"{where}: key 'scene.deflection_scale' = {cfg['deflection_scale']}: "
                         "must lie in [deflection_scale_min, deflection_scale_max]")
    if cfg["playback_speed"] not in cfg["playback_speeds"]:
        raise InputError(f"{where}: key 'scene.playback_speed' = {cfg['playback_speed']}: "
                         "must be one of playback_speeds")
    return cfg


def load_scene_config(path: str | Path | None = None) -> dict[str, Any]:
    """The checked ``[scene]`` section of ``config/server.toml`` (or of ``path``)."""
    path = Path(path) if path is not None else config_dir() / "server.toml"
    return check_scene_config(read_toml(path).get("scene"), str(path))


# ---- rotations ------------------------------------------------------------------------
def quaternion_wxyz(R: np.ndarray) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method: the
    largest of the four candidates is divided by, so it is accurate for every angle).
    Plain floats: it runs for every drawn body at every frame."""
    (a, b, c), (d, e, f), (g, h, i) = np.asarray(R, dtype=float).tolist()
    t = a + e + i
    k = max(range(4), key=(t, a, e, i).__getitem__)
    if k == 0:
        w = 0.5 * math.sqrt(1.0 + t)
        q = (w, (h - f) / (4 * w), (c - g) / (4 * w), (d - b) / (4 * w))
    elif k == 1:
        x = 0.5 * math.sqrt(max(1.0 + 2 * a - t, 0.0))
        q = ((h - f) / (4 * x), x, (b + d) / (4 * x), (c + g) / (4 * x))
    elif k == 2:
        y = 0.5 * math.sqrt(max(1.0 + 2 * e - t, 0.0))
        q = ((c - g) / (4 * y), (b + d) / (4 * y), y, (f + h) / (4 * y))
    else:
        z = 0.5 * math.sqrt(max(1.0 + 2 * i - t, 0.0))
        q = ((d - b) / (4 * z), (c + g) / (4 * z), (f + h) / (4 * z), z)
    norm = math.sqrt(sum(v * v for v in q))
    sign = 1.0 if q[0] >= 0 else -1.0  # one of the two signs, so equal poses compare equal
    return np.array([sign * v / norm for v in q])


def rotation_taking_x_to(direction: np.ndarray) -> np.ndarray:
    """The smallest rotation that turns the x axis onto ``direction`` (Rodrigues)."""
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    ex = np.array([1.0, 0.0, 0.0])
    axis = np.cross(ex, d)
    s, c = np.linalg.norm(axis), float(ex @ d)
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([-1.0, -1.0, 1.0])
    k = axis / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * K + (1 - c) * K @ K


# ---- poses --------------------------------------------------------------------------
@dataclass(frozen=True)
class BodyPose:
    """A body frame in O: ``world = position_m + rotation @ local``."""

    position_m: np.ndarray
    rotation: np.ndarray

    @property
    def wxyz(self) -> np.ndarray:
        return quaternion_wxyz(self.rotation)

    def point(self, local_m) -> np.ndarray:
        return self.position_m + self.rotation @ np.asarray(local_m, dtype=float)

    def child(self, offset_m, rotation: np.ndarray | None = None) -> BodyPose:
        """A frame fixed on this body at ``offset_m`` (body axes), turned by ``rotation``."""
        R = self.rotation if rotation is None else self.rotation @ rotation
        return BodyPose(self.point(offset_m), R)


def _vector(value, n: int, name: str) -> np.ndarray:
    a = np.asarray(value, dtype=float).reshape(-1)
    if a.shape != (n,) or not np.isfinite(a).all():
        raise InputError(f"scene pose: {name} must be {n} finite numbers (got {value!r})")
    return a


@dataclass
class ScenePose:
    """One pose of the car to draw (all SI; coordinates relative to rest, as the model's).

    ``sledge_q``: x, y, z (m) and Cardan alpha, beta, gamma (rad) of the sledge's C_s
    relative to its nominal position; ``frame_q``: alpha_b, beta_b, gamma_b (rad) of the
    frame + cabin relative to the sledge about B_s; ``forces_N``: f1, f2;
    ``residual_mps2``: the cabin IMU's residual acceleration (measured minus predicted).
    """

    t_s: float = 0.0
    travel_m: float = 0.0
    sledge_q: np.ndarray = field(default_factory=lambda: np.zeros(6))
    frame_q: np.ndarray = field(default_factory=lambda: np.zeros(3))
    forces_N: np.ndarray = field(default_factory=lambda: np.zeros(2))
    residual_mps2: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        if not (is_finite_number(self.t_s) and is_finite_number(self.travel_m)):
            raise InputError(f"scene pose: t_s and travel_m must be finite numbers "
                             f"(got {self.t_s!r}, {self.travel_m!r})")
        self.t_s, self.travel_m = float(self.t_s), float(self.travel_m)
        self.sledge_q = _vector(self.sledge_q, 6, "sledge_q")
        self.frame_q = _vector(self.frame_q, 3, "frame_q")
        self.forces_N = _vector(self.forces_N, 2, "forces_N")
        self.residual_mps2 = _vector(self.residual_mps2, 3, "residual_mps2")

    @classmethod
    def from_output(cls, out: TwinOutput, travel_m: float | None = None) -> ScenePose:
        return pose_from_output(out, travel_m)


def pose_from_output(out: TwinOutput, travel_m: float | None = None) -> ScenePose:
    """The pose at the last sample of one live twin output batch.

    ``travel_m`` defaults to the batch's own travel position (``out.travel_end[0]``).
    The residual is the per-axis RMS of the batch's residual acceleration (the first
    three columns: specific force), so one noisy sample does not flicker the colour.
    """
    if travel_m is None:
        travel_m = float(out.travel_end[0])
    n = len(out.residual)
    residual = np.sqrt(np.mean(np.asarray(out.residual)[:, :3] ** 2, axis=0))
    return ScenePose(t_s=(out.t0_ns + (n - 1) * out.dt_ns) * 1e-9, travel_m=travel_m,
                     sledge_q=out.sledge_q_end, frame_q=np.asarray(out.x_end)[:3],
                     forces_N=out.forces_end_N, residual_mps2=residual)


@dataclass
class SceneTrack:
    """A recording to play back: one row per sample (SI, as :class:`ScenePose`)."""

    t_s: np.ndarray          # (n,), increasing
    sledge_q: np.ndarray     # (n, 6)
    frame_q: np.ndarray      # (n, 3)
    forces_N: np.ndarray     # (n, 2)
    residual_mps2: np.ndarray  # (n, 3)
    travel_s_m: np.ndarray   # (n,)

    def __post_init__(self) -> None:
        self.t_s = np.asarray(self.t_s, dtype=float).reshape(-1)
        n = len(self.t_s)
        if n < 2:
            raise InputError(f"scene track: needs two or more samples (got {n})")
        if not np.isfinite(self.t_s).all() or np.any(np.diff(self.t_s) <= 0):
            raise InputError("scene track: t_s must be finite and increasing")
        for name, width in (("sledge_q", 6), ("frame_q", 3), ("forces_N", 2),
                            ("residual_mps2", 3), ("travel_s_m", 1)):
            a = np.asarray(getattr(self, name), dtype=float)
            a = a.reshape(n) if width == 1 and a.size == n else a
            if a.shape != ((n,) if width == 1 else (n, width)) or not np.isfinite(a).all():
                raise InputError(f"scene track: {name} must be finite, shape "
                                 f"{(n,) if width == 1 else (n, width)} (got {a.shape})")
            setattr(self, name, a)

    def __len__(self) -> int:
        return len(self.t_s)

    @property
    def sample_period_s(self) -> float:
        return float(np.median(np.diff(self.t_s)))

    def index_at(self, t_s: float) -> int:
        """The sample nearest to ``t_s`` (clipped to the track)."""
        k = int(np.searchsorted(self.t_s, t_s))
        if k <= 0:
            return 0
        if k >= len(self.t_s):
            return len(self.t_s) - 1
        return k if self.t_s[k] - t_s < t_s - self.t_s[k - 1] else k - 1

    def pose(self, k: int) -> ScenePose:
        return ScenePose(self.t_s[k], self.travel_s_m[k], self.sledge_q[k], self.frame_q[k],
                         self.forces_N[k], self.residual_mps2[k])


# ---- what is drawn ------------------------------------------------------------------
@dataclass(frozen=True)
class Box:
    """A box centred at ``pose`` with edges ``size_m`` along its axes; ``style`` names
    its look (``color_<style>_rgb`` in the config)."""

    name: str
    pose: BodyPose
    size_m: np.ndarray
    style: str
    visible: bool = True
    moves: bool = True  # False: the same at every pose (walls, rails)


@dataclass(frozen=True)
class Arrow:
    start_m: np.ndarray
    end_m: np.ndarray
    force_N: float

    @property
    def length_m(self) -> float:
        return float(np.linalg.norm(self.end_m - self.start_m))


@dataclass(frozen=True)
class CarDrawing:
    """The drawn car at one pose: body frames, boxes, marked points, actuator coordinates."""

    scale: float             # the deflection scale drawn (may be below the one asked for)
    sledge: BodyPose         # at C_s, sledge axes
    frame: BodyPose          # at B_s, frame + cabin axes
    passive: tuple[BodyPose, BodyPose]  # eu_i at C_eu, actuator axes
    active: tuple[BodyPose, BodyPose]   # el_i at C_el, actuator axes
    boxes: list[Box]
    points: dict[str, np.ndarray]  # Bs, P0, Su, Be1, Se1 (via the chain), Se1_rail, ...
    stroke_m: np.ndarray     # l1, l2
    beta_rad: np.ndarray     # beta_1, beta_2
    gamma_rad: np.ndarray    # gamma_1, gamma_2


def equivalent_cuboid_m(mass_kg: float, inertia_kgm2, min_edge_m: float) -> np.ndarray:
    """Edges of the solid cuboid with this mass and principal inertia about its centre:
    I_x = m (b^2 + c^2) / 12 and so on, so a^2 = 6 (I_y + I_z - I_x) / m. An edge
    below ``min_edge_m`` (a flat plate: I_eu even gives a^2 < 0) is drawn that thick."""
    Ix, Iy, Iz = inertia_kgm2
    sq = 6.0 / mass_kg * np.array([Iy + Iz - Ix, Ix + Iz - Iy, Ix + Iy - Iz])
    return np.maximum(np.sqrt(np.clip(sq, 0.0, None)), min_edge_m)


CLOSING_RETRIES = 8  # halvings of the drawn scale before drawing the true pose


class SceneGeometry:
    """The drawing of one parameter set: the car at a pose, its force arrows, the shaft.

    Holds a :class:`~twin.model.car.CarModel` (variant "twin") for the closing condition;
    not thread-safe (the model's workspace is shared), so one caller at a time.
    """

    def __init__(self, params: Params, scene_cfg: dict[str, Any]):
        self.params = params
        self.cfg = scene_cfg
        self.model = CarModel(params, "twin")
        self.points = params.points
        v = params.values
        t_min = scene_cfg["min_plate_thickness_m"]
        self.sledge_size_m = equivalent_cuboid_m(v["bodies.sledge.mass_kg"],
                                                 v["bodies.sledge.inertia_kgm2"], t_min)
        self.passive_size_m = equivalent_cuboid_m(v["bodies.actuator_passive.mass_kg"],
                                                  v["bodies.actuator_passive.inertia_kgm2"],
                                                  t_min)
        self.active_size_m = equivalent_cuboid_m(v["bodies.actuator_active.mass_kg"],
                                                 v["bodies.actuator_active.inertia_kgm2"],
                                                 t_min)
        self.frame_parts = self._frame_parts()
        self._frame_equilibrium_q: np.ndarray | None = None

    def reference_frame_q(self, about: str) -> np.ndarray:
        """The frame pose the deflection is scaled about: rest (zero) or the static
        equilibrium under gravity with the sledge at rest and no actuator force."""
        if about == "rest":
            return np.zeros(3)
        if about != "equilibrium":
            raise InputError(f"scene: deflection about {about!r}: expected one of "
                             f"{DEFLECTION_REFERENCES}")
        if self._frame_equilibrium_q is None:
            self._frame_equilibrium_q = self.model.equilibrium()[:3].copy()
        return self._frame_equilibrium_q

    # ---- the car ------------------------------------------------------------------
    def drawn_scale(self, sledge_q, frame_dq, deflection_scale: float) -> float:
        """The scale drawn: ``deflection_scale``, lowered so that no drawn angle exceeds
        ``max_drawn_rotation_rad`` and no drawn offset ``max_drawn_offset_m``
        (``frame_dq``: the frame's deflection from the reference pose)."""
        scale = float(deflection_scale)
        angle = max(np.max(np.abs(sledge_q[3:])), np.max(np.abs(frame_dq)))
        offset = np.max(np.abs(sledge_q[:3]))
        if angle * scale > self.cfg["max_drawn_rotation_rad"]:
            scale = self.cfg["max_drawn_rotation_rad"] / angle
        if offset * scale > self.cfg["max_drawn_offset_m"]:
            scale = self.cfg["max_drawn_offset_m"] / offset
        return scale

    def actuator_coordinates(self, sledge_q, frame_q) -> tuple[np.ndarray, ...]:
        """(l, beta, gamma) of both actuators from the closing condition (eq. 1), as the
        model solves it (its outputs Y_STROKE, Y_ACT_BETA, Y_ACT_GAMMA)."""
        U = self.model.inputs(sledge_q=sledge_q)
        Y = self.model.evaluate(self.model.state(frame_q), U)[1]
        out = (Y[L.Y_STROKE:L.Y_STROKE + 2], Y[L.Y_ACT_BETA:L.Y_ACT_BETA + 2],
               Y[L.Y_ACT_GAMMA:L.Y_ACT_GAMMA + 2])
        if not all(np.isfinite(a).all() for a in out):
            raise InputError("scene: the closing condition (eq. 1) has no solution at the "
                             "drawn pose (deflection too large)")
        return tuple(a.copy() for a in out)

    def car(self, sledge_q, frame_q, deflection_scale: float = 1.0,
            about: str = "rest") -> CarDrawing:
        """The car at a pose, deflections times ``deflection_scale`` about the reference
        ``about`` ("rest" or "equilibrium", see the module).

        The chain is the model's (docs/model.md "Points", eq. 1): C_s = C_s^0 + r_s,
        R_s = Rx Ry Rz(alpha_s, beta_s, gamma_s); B_s = C_s + R_s (C_s -> B_s);
        R_b = R_s Rx Ry Rz(alpha_b, beta_b, gamma_b); B_ei = B_s + R_b (B_s -> B_ei);
        R_eui = R_b Ry(beta_i) Rz(gamma_i); a point p of el_i at stroke 0 is at
        B_ei + R_eui (p + l_i e_x), so S_ei = B_ei + R_eui (B_e -> S_e + l_i e_x).
        """
        sledge_q = _vector(sledge_q, 6, "sledge_q")
        frame_q = _vector(frame_q, 3, "frame_q")
        frame_ref = self.reference_frame_q(about)
        scale = self.drawn_scale(sledge_q, frame_q - frame_ref, deflection_scale)
        for _ in range(CLOSING_RETRIES):
            sq, fq = scale * sledge_q, frame_ref + scale * (frame_q - frame_ref)
            try:
                stroke, beta, gamma = self.actuator_coordinates(sq, fq)
                break
            except InputError:  # the chain cannot close that far out: draw it less scaled
                scale /= 2
        else:
            sq, fq = sledge_q, frame_q
            stroke, beta, gamma = self.actuator_coordinates(sq, fq)
            scale = 1.0
        pts = self.points
        sledge = BodyPose(pts["Cs_O"] + sq[:3], rpy_matrix(sq[3:]))
        frame = BodyPose(sledge.point(pts["Cs_to_Bs"]), sledge.rotation @ rpy_matrix(fq))
        points = {"Bs": frame.position_m, "P0": frame.point(pts["Bs_to_P0"]),
                  "Su": sledge.point(pts["Cs_to_Su"])}
        passive, active = [], []
        boxes = [Box("car/sledge", sledge, self.sledge_size_m, "sledge")]
        for i in ACTUATORS:
            joint = frame.child(pts[f"Bs_to_Be{i}"], rpy_matrix((0.0, beta[i - 1],
                                                                  gamma[i - 1])))
            slide = np.array([stroke[i - 1], 0.0, 0.0])
            eu = joint.child(pts[f"Be_to_Ceu{i}"])
            el = joint.child(pts[f"Be_to_Cel{i}"] + slide)
            passive.append(eu)
            active.append(el)
            points[f"Be{i}"] = joint.position_m
            points[f"Se{i}"] = joint.point(pts[f"Be_to_Se{i}"] + slide)
            points[f"Se{i}_rail"] = pts[f"Se{i}_O"]
            boxes += [Box(f"car/actuator{i}/passive", eu, self.passive_size_m, "passive"),
                      Box(f"car/actuator{i}/active", el, self.active_size_m, "active"),
                      self._roller_arm(i, el, points[f"Se{i}"])]
        boxes += [Box(f"car/frame/{name}", frame.child(centre), size, "frame")
                  for name, centre, size in self.frame_parts]
        boxes.append(Box("car/cabin", frame.child(self._cabin_centre_from_Bs()),
                         np.asarray(self.cfg["cabin_size_m"]), "cabin"))
        return CarDrawing(scale, sledge, frame, tuple(passive), tuple(active), boxes, points,
                          stroke, beta, gamma)

    def _cabin_centre_from_Bs(self) -> np.ndarray:
        """The cabin box stands on P_0, the centre of its floor (frame axes)."""
        return self.points["Bs_to_P0"] + np.array([0.0, 0.0, self.cfg["cabin_size_m"][2] / 2])

    def cabin_top_from_Bs(self) -> np.ndarray:
        return self.points["Bs_to_P0"] + np.array([0.0, 0.0, self.cfg["cabin_size_m"][2]])

    def _frame_parts(self) -> list[tuple[str, np.ndarray, np.ndarray]]:
        """(name, centre, size) of the L-shaped mounting frame's boxes in frame axes from
        B_s: the post, and per actuator a fork under the cabin floor with a hanger down to
        the joint B_ei. The forks' tops are the floor (P_0's height)."""
        c, pts = self.cfg, self.points
        floor_z = pts["Bs_to_P0"][2]
        fork_w, fork_h = c["frame_fork_section_m"]
        fork_bottom = floor_z - fork_h
        fx0, fx1 = c["frame_fork_x_range_from_Bs_m"]
        px0, px1 = c["frame_post_x_range_from_Bs_m"]
        fork_y = [pts[f"Bs_to_Be{i}"][1] for i in ACTUATORS]
        post_w = 2 * max(abs(y) for y in fork_y) + fork_w
        post_top = c["frame_post_top_from_Bs_m"]
        parts = [("post", np.array([(px0 + px1) / 2, 0.0, (post_top + fork_bottom) / 2]),
                  np.array([px1 - px0, post_w, post_top - fork_bottom]))]
        hx, hy = c["frame_hanger_section_m"]
        for i, y in zip(ACTUATORS, fork_y, strict=True):
            be = pts[f"Bs_to_Be{i}"]
            parts.append((f"fork{i}", np.array([(fx0 + fx1) / 2, y, floor_z - fork_h / 2]),
                          np.array([fx1 - fx0, fork_w, fork_h])))
            parts.append((f"hanger{i}", np.array([be[0], be[1], (fork_bottom + be[2]) / 2]),
                          np.array([hx, hy, fork_bottom - be[2]])))
        return parts

    def _roller_arm(self, i: int, el: BodyPose, se_m: np.ndarray) -> Box:
        """The active part's arm from its centre C_el out to its guide rollers at S_ei."""
        span = se_m - el.position_m
        R = rotation_taking_x_to(span)
        t = self.cfg["roller_arm_section_m"]
        return Box(f"car/actuator{i}/roller_arm", BodyPose(el.position_m + span / 2, R),
                   np.array([np.linalg.norm(span), t, t]), "active")

    # ---- forces and residual -----------------------------------------------------------
    def force_arrows(self, car: CarDrawing, forces_N) -> list[Arrow]:
        """One arrow per actuator along its x axis, on the frame: f > 0 pushes the frame to
        +x (docs/model.md "Forces"; the parameter set's force_sign applies), length
        proportional to |f| (``force_arrow_m_per_N``), drawn below the active part."""
        forces_N = _vector(forces_N, 2, "forces_N")
        sign = self.params["actuator.force_sign"]
        arrows = []
        for el, f in zip(car.active, forces_N, strict=True):
            start = el.point(self.cfg["force_arrow_offset_m"])
            along = el.rotation[:, 0] * (sign * f * self.cfg["force_arrow_m_per_N"])
            arrows.append(Arrow(start, start + along, float(f)))
        return arrows

    def residual_color(self, residual_mps2) -> tuple[int, int, int]:
        """|residual| on the colour map: stops evenly spaced from 0 to full scale."""
        stops = np.asarray(self.cfg["residual_colormap_rgb"], dtype=float)
        level = np.linalg.norm(_vector(residual_mps2, 3, "residual_mps2"))
        u = min(level / self.cfg["residual_full_scale_mps2"], 1.0) * (len(stops) - 1)
        k = min(int(u), len(stops) - 2)
        rgb = stops[k] + (u - k) * (stops[k + 1] - stops[k])
        return tuple(int(round(c)) for c in rgb)

    # ---- the shaft --------------------------------------------------------------------
    def rail_points(self) -> list[np.ndarray]:
        """Where each guide rail runs (x, y in O): through its S_e rail point, so the
        closing condition's fixed point lies on the drawn rail."""
        return [self.points[f"Se{i}_O"][:2] for i in ACTUATORS]

    def shaft(self, travel_m: float) -> list[Box]:
        """The shaft around the car at travel position ``travel_m`` (m, + up).

        Rails and walls are uniform in z, so they stay; the rail brackets and landing
        marks are a fixed pool that wraps around the view height, each drawn at its
        shaft height minus s, so they run down past the car as it travels up.
        """
        c = self.cfg
        height = c["shaft_view_height_m"]
        eye = BodyPose(np.zeros(3), np.eye(3))
        wall_t, back_x, side_y = c["wall_thickness_m"], c["back_wall_x_m"], c["side_wall_y_m"]
        depth = c["shaft_depth_m"]
        boxes = [
            Box("shaft/back_wall", eye.child([back_x - wall_t / 2, 0.0, 0.0]),
                np.array([wall_t, 2 * side_y, height]), "wall", moves=False),
            Box("shaft/side_wall", eye.child([back_x + depth / 2, side_y + wall_t / 2, 0.0]),
                np.array([depth, wall_t, height]), "wall", moves=False),
        ]
        rail_x_size, rail_y_size = c["rail_section_m"]
        bracket_y, bracket_z = c["rail_bracket_section_m"]
        for i, (x, y) in zip(ACTUATORS, self.rail_points(), strict=True):
            boxes.append(Box(f"shaft/rail{i}", eye.child([x, y, 0.0]),
                             np.array([rail_x_size, rail_y_size, height]), "rail", moves=False))
            bracket_len = x - rail_x_size / 2 - back_x
            for k, z in enumerate(self.moving_feature_heights(c["rail_bracket_spacing_m"],
                                                              travel_m)):
                boxes.append(Box(f"shaft/rail{i}/bracket{k}",
                                 eye.child([back_x + bracket_len / 2, y, z]),
                                 np.array([bracket_len, bracket_y, bracket_z]), "bracket",
                                 visible=abs(z) <= height / 2))
        mark_d, mark_h = c["landing_mark_depth_m"], c["landing_mark_height_m"]
        for k, z in enumerate(self.moving_feature_heights(c["landing_spacing_m"], travel_m)):
            boxes.append(Box(f"shaft/landing{k}",
                             eye.child([back_x + depth / 2, side_y - mark_d / 2, z]),
                             np.array([depth, mark_d, mark_h]), "landing",
                             visible=abs(z) <= height / 2))
        return boxes

    def moving_feature_heights(self, spacing_m: float, travel_m: float) -> np.ndarray:
        """Heights in O of features every ``spacing_m`` up the shaft (at shaft heights
        k * spacing), for a pool wrapping over at least the view height."""
        count = math.ceil(self.cfg["shaft_view_height_m"] / spacing_m) + 1
        period = count * spacing_m
        k = np.arange(count)
        # pool slot k shows the feature at shaft height j * spacing with j = k (mod count)
        return np.mod(k * spacing_m - travel_m + period / 2, period) - period / 2
