"""The 3D view of one car in its shaft, on a viser server.

:class:`CarScene` draws what :mod:`twin.server.scene_geometry` computes: the shaft
(walls, guide rails with brackets, landing marks), the sledge, the mounting frame with
the cabin, both actuators (passive and active parts in different colours, the active
part's arm out to its guide rollers S_e), the IMU points P_0 and S_u, the rail points
S_e, one force arrow per actuator and the cabin's residual as its colour. The GUI holds
the car's label, the deflection scale, and a timeline for recordings.

Two modes: ``"live"`` draws the poses given to :meth:`CarScene.show`; ``"playback"``
draws the samples of the track given to :meth:`CarScene.load_track`, stepped by the time
slider or played by a ticker thread at ``update_hz``. Every pose update is one
``server.atomic()`` batch of position, orientation and property messages.

Who may change what is shown: the scene and its GUI are shared by every viewer, and the
viser port has no login. Any viewer may look and move its own camera; the controls
(scale, deflection reference, source, play, time, speed) change the shared view only for
the server's own code (the API's ``POST /api/scene``, which needs the token) and for a
viewer that typed the API token into its own "API token" field (a per-client field, seen
by nobody else). A change from any other viewer is put back at once (and at the latest
by the next tick, for a client that changed a value without being a registered client),
and that viewer is told why. What is drawn is read from this object's own state, never
from a GUI value a client can write (viser lets a client set any property of a shared
control, even a disabled one). Without a token (``token=None``) no viewer may change it.
"""

from __future__ import annotations

import contextlib
import logging
import math
import numbers
import secrets
import threading
import time
from typing import Any

import numpy as np
import viser

from twin.errors import InputError
from twin.params import Params
from twin.server.scene_geometry import (
    ACTUATORS,
    DEFLECTION_REFERENCES,
    CarDrawing,
    SceneGeometry,
    ScenePose,
    SceneTrack,
    check_scene_config,
)

log = logging.getLogger("twin.server.scene")

MODES = ("live", "playback")
MARKERS = {  # node name: (point of CarDrawing.points, radius key, colour key)
    "car/bearing": ("Bs", "bearing_marker_radius_m", "color_bearing_rgb"),
    "car/imu_cabin": ("P0", "imu_marker_radius_m", "color_imu_cabin_rgb"),
    "car/imu_sledge": ("Su", "imu_marker_radius_m", "color_imu_sledge_rgb"),
    **{f"car/actuator{i}/rollers": (f"Se{i}", "rail_point_radius_m", "color_chain_point_rgb")
       for i in ACTUATORS},
    **{f"shaft/rail_points/rail{i}": (f"Se{i}_rail", "rail_point_radius_m",
                                      "color_rail_point_rgb") for i in ACTUATORS},
}
OPACITY_KEYS = {"sledge": "sledge_opacity", "cabin": "cabin_opacity"}


def _slider_precision(step: float) -> int:
    """Decimals that show a slider step."""
    return max(0, math.ceil(-math.log10(step) - 1e-9))


class CarScene:
    """One car on a viser server: live poses or a recording's playback.

    Parameters
    ----------
    server : viser.ViserServer
    params : Params
        The parameter set the car is drawn from (and the model solving eq. 1).
    scene_cfg : dict
        The ``[scene]`` section of ``config/server.toml`` (checked here).
    car_label : str
        The car's name, shown in the GUI and above the cabin.
    token : str, optional
        The API token: a viewer that types it into its "API token" field may use the
        controls. None: the controls change nothing for any viewer.
    """

    def __init__(self, server: viser.ViserServer, params: Params, scene_cfg: dict[str, Any],
                 *, car_label: str = "", token: str | None = None):
        self.server = server
        self.cfg = check_scene_config(scene_cfg)
        self.update_period_s = 1.0 / self.cfg["update_hz"]
        self._lock = threading.RLock()  # show(), GUI callbacks and the ticker share it
        self._token = token or None
        self._authorized: set[int] = set()  # viser client ids that gave the token
        self._client_status: dict[int, Any] = {}  # their "controls locked" line
        self._syncing = False  # the GUI is being set from the state: not a user's change
        # what is shown: the GUI displays it, a client's GUI value never decides it
        self._scale = float(self.cfg["deflection_scale"])
        self._about = self.cfg["deflection_about"]
        self._t_rel_s = 0.0
        self._duration_s = 0.0
        self._speed = f"{self.cfg['playback_speed']:g}x"
        self._label = car_label
        self._geometry = SceneGeometry(params, self.cfg)
        self.nodes: dict[str, Any] = {}
        self.pose = ScenePose()
        self.live_pose = self.pose
        self.drawing: CarDrawing | None = None
        self.track: SceneTrack | None = None
        self._mode = "live"
        self._playing = False
        self._pending: ScenePose | None = None
        self._last_draw_s = -math.inf
        self._last_tick_s = time.monotonic()
        self._set_up_view()
        self._build_nodes(car_label)
        self._build_gui(car_label)
        server.on_client_connect(self._client_connected)
        server.on_client_disconnect(self._client_disconnected)
        self._draw(self.pose)
        self._last_draw_s = -math.inf  # the first live pose is drawn at once
        self._stop = threading.Event()
        self._ticker = threading.Thread(target=self._tick_loop, name="car-scene", daemon=True)
        self._ticker.start()

    # ---- public API ---------------------------------------------------------------------
    @property
    def params(self) -> Params:
        return self._geometry.params

    @property
    def mode(self) -> str:
        return self._mode

    @mode.setter
    def mode(self, mode: str) -> None:
        if mode not in MODES:
            raise InputError(f"scene: unknown mode {mode!r} (choose from {MODES})")
        with self._lock:
            if mode == "playback" and self.track is None:
                self._show_state()
                raise InputError("scene: no recording loaded for playback (load_track)")
            if mode == self._mode:
                self._show_state()
                return
            self._mode = mode
            self.pause()
            self._show_state()
            if mode == "live":
                self._draw(self.live_pose)
            else:
                self._draw_track_time(self._t_rel_s)

    def show(self, pose: ScenePose, *, force: bool = False) -> bool:
        """Draw a live pose; True if drawn now. A caller pacing itself at update_hz is
        drawn at once; one calling faster is thinned: a pose within half a period of the
        last drawn one waits (the newest only) for the ticker thread. ``force`` draws at
        once. In playback mode the pose is kept for going live."""
        with self._lock:
            self.live_pose = pose
            if self._mode != "live":
                return False
            # half a period: a caller's own timer jitter never delays its pose
            if force or time.monotonic() - self._last_draw_s >= self.update_period_s / 2:
                self._pending = None
                self._draw(pose)
                return True
            self._pending = pose
            return False

    def set_params(self, params: Params) -> None:
        """Draw from another parameter set (new body sizes, points, closing condition)."""
        geometry = SceneGeometry(params, self.cfg)
        # drawn once before it replaces the old one: a set without a closed chain at this
        # pose raises here and leaves the view as it was
        drawing = geometry.car(self.pose.sledge_q, self.pose.frame_q)
        with self._lock:
            self._geometry = geometry
            with self.server.atomic():
                for box in drawing.boxes:
                    self.nodes[box.name].dimensions = tuple(float(v) for v in box.size_m)
            self._draw(self.pose)

    def load_track(self, track: SceneTrack) -> None:
        """Show a recording: playback mode, paused at its first sample."""
        with self._lock:
            self.track = track
            self._playing = False
            self._duration_s = float(track.t_s[-1] - track.t_s[0])
            self._t_rel_s = 0.0
            self._mode = "live"  # so that the setter below switches and draws
            self._show_state()
            self.mode = "playback"

    def set_deflection_scale(self, scale: float) -> float:
        """Set the slider (clipped to its range) and redraw; returns the value set."""
        if not (isinstance(scale, numbers.Real) and not isinstance(scale, bool)
                and math.isfinite(scale) and scale > 0):
            raise InputError(f"scene: deflection scale must be a number > 0 (got {scale!r})")
        value = self._clip_scale(float(scale))
        with self._lock:
            changed = value != self._scale
            self._scale = value
            self._show_state()
            if changed:
                self._draw(self.pose)
        return value

    @property
    def deflection_scale(self) -> float:
        return self._scale

    def set_car_label(self, text: str) -> None:
        with self._lock:
            self._label = text
            self._show_state()
            self.nodes["car/label"].text = text or " "

    def play(self) -> None:
        """Play the track from the time slider's position (from the start at its end)."""
        with self._lock:
            if self.track is None:
                raise InputError("scene: no recording loaded to play (load_track)")
            if self._mode != "playback":
                self.mode = "playback"
            if self._t_rel_s >= self._duration_s:
                self._t_rel_s = 0.0
                self._draw_track_time(0.0)
            self._playing = True
            self._last_tick_s = time.monotonic()
            self._show_play_state()

    def pause(self) -> None:
        with self._lock:
            self._playing = False
            self._show_play_state()

    @property
    def playing(self) -> bool:
        return self._playing

    @property
    def playback_speed(self) -> float:
        return float(self._speed.rstrip("x"))

    @property
    def playback_time_s(self) -> float:
        """The time slider's position shown: from the recording's start (s)."""
        return self._t_rel_s

    def authorized(self, client_id: int) -> bool:
        """Has this viser client given the API token (may it use the controls)?"""
        return client_id in self._authorized

    def close(self) -> None:
        """Stop the ticker thread (the nodes stay on the server)."""
        self._stop.set()
        self._ticker.join(timeout=2.0)

    # ---- building ------------------------------------------------------------------------
    def _set_up_view(self) -> None:
        """z up (the shaft's frame), camera from the -y side and the door, on the car."""
        self.server.scene.set_up_direction("+z")
        camera = self.server.initial_camera
        camera.position = tuple(self.cfg["camera_position_m"])
        camera.look_at = tuple(self.cfg["camera_look_at_m"])
        camera.up = (0.0, 0.0, 1.0)

    def _color(self, style: str) -> tuple[int, int, int]:
        return self.cfg[f"color_{style}_rgb"]

    def _build_nodes(self, car_label: str) -> None:
        scene, c = self.server.scene, self.cfg
        drawing = self._geometry.car(self.pose.sledge_q, self.pose.frame_q)
        rest_color = self._geometry.residual_color(np.zeros(3))
        for box in self._geometry.shaft(0.0) + drawing.boxes:
            opacity = c[OPACITY_KEYS[box.style]] if box.style in OPACITY_KEYS else None
            color = rest_color if box.style == "cabin" else self._color(box.style)
            self.nodes[box.name] = scene.add_box(
                box.name, color=color, dimensions=tuple(float(v) for v in box.size_m),
                opacity=opacity, position=box.pose.position_m, wxyz=box.pose.wxyz,
                visible=box.visible)
        for name, (point, radius_key, color_key) in MARKERS.items():
            self.nodes[name] = scene.add_icosphere(
                name, radius=c[radius_key], color=c[color_key],
                position=drawing.points[point])
        for i in ACTUATORS:
            name = f"car/actuator{i}/force"
            self.nodes[name] = scene.add_arrows(
                name, points=np.zeros((1, 2, 3)), colors=c["color_force_positive_rgb"],
                shaft_radius=c["force_arrow_shaft_radius_m"],
                head_radius=c["force_arrow_head_radius_m"],
                head_length=c["force_arrow_head_length_m"], visible=False)
        self.nodes["car/label"] = scene.add_label(
            "car/label", car_label or " ", position=self._label_position(drawing),
            anchor="bottom-center")

    def _build_gui(self, car_label: str) -> None:
        gui, c = self.server.gui, self.cfg
        with gui.add_folder("Car"):
            self.gui_label = gui.add_text("Car", car_label, disabled=True)
            self.gui_scale = gui.add_slider(
                "Deflection x", c["deflection_scale_min"], c["deflection_scale_max"],
                c["deflection_scale_step"], c["deflection_scale"],
                hint="deflections from rest times this; 1 = true pose")
            self.gui_about = gui.add_dropdown("Deflection about", DEFLECTION_REFERENCES,
                                              initial_value=c["deflection_about"])
            self.gui_drawn_scale = gui.add_number(
                "Drawn x", c["deflection_scale"], disabled=True,
                hint="the scale drawn: lower when a deflection would be too large to draw")
            self.gui_mode = gui.add_dropdown("Source", MODES, initial_value="live")
        with gui.add_folder("Recording"):
            self.gui_play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY, disabled=True)
            # a placeholder range until a track is loaded (the slider is disabled)
            self.gui_time = gui.add_slider("Time (s)", 0.0, 1.0, 0.01, 0.0, disabled=True,
                                           hint="from the recording's start")
            self.gui_speed = gui.add_dropdown(
                "Speed", [f"{v:g}x" for v in c["playback_speeds"]],
                initial_value=f"{c['playback_speed']:g}x", disabled=True)
        self._speeds = tuple(f"{v:g}x" for v in c["playback_speeds"])
        self.gui_scale.on_update(self._guarded(self._scale_from_gui))
        self.gui_about.on_update(self._guarded(self._about_from_gui))
        self.gui_mode.on_update(self._guarded(self._mode_from_gui))
        self.gui_play.on_click(self._guarded(self._play_from_gui))
        self.gui_time.on_update(self._guarded(self._time_from_gui))
        self.gui_speed.on_update(self._guarded(self._speed_from_gui))
        for display in (self.gui_label, self.gui_drawn_scale):  # shown, never an input
            display.on_update(self._guarded(lambda value: self._show_state()))

    # ---- who may use the controls ---------------------------------------------------------
    def _guarded(self, apply):
        """A GUI callback that applies ``apply(value)`` for the server's own code and an
        authorized viewer, and puts the shared GUI back for anyone else."""
        def callback(event) -> None:
            with self._lock:
                if self._syncing:
                    return
                if event.client_id is not None and event.client_id not in self._authorized:
                    self._show_state()
                    self._tell_locked(event.client)
                    return
                apply(event.target.value)
        return callback

    def _client_connected(self, client) -> None:
        """Each viewer's own token field and status line (nobody else sees them)."""
        with client.gui.add_folder("Access"):
            status = client.gui.add_markdown(self._locked_text())
            field = None
            if self._token is not None:
                field = client.gui.add_text("API token", "", hint="the token twin serve "
                                            "printed: this viewer may then use the controls")
        self._client_status[client.client_id] = status
        if field is not None:
            field.on_update(lambda event: self._token_from_gui(client, field, status))

    def _client_disconnected(self, client) -> None:
        self._authorized.discard(client.client_id)
        self._client_status.pop(client.client_id, None)

    def _token_from_gui(self, client, field, status) -> None:
        """The field sends every keystroke: it unlocks once it holds the whole token
        (then it is emptied, so the token does not stay on the page)."""
        given = field.value
        if given and secrets.compare_digest(given.encode(), self._token.encode()):
            self._authorized.add(client.client_id)
            field.value = ""
            status.content = "Controls unlocked for this viewer."

    def _locked_text(self) -> str:
        if self._token is None:
            return "Controls: read-only here (POST /api/scene with the API token)."
        return ("Controls locked: enter the API token below to use them (or POST "
                "/api/scene). Your camera is yours alone.")

    def _tell_locked(self, client) -> None:
        status = None if client is None else self._client_status.get(client.client_id)
        if status is not None:
            status.content = "Not changed: " + self._locked_text()

    def _show_state(self) -> None:
        """Set every shared control from the state (a viewer's change put back too)."""
        with self._lock:
            self._syncing = True
            try:
                with self.server.atomic():
                    self._sync_controls()
            finally:
                self._syncing = False

    def _sync_controls(self) -> None:
        no_track = self.track is None
        step = (min(self.track.sample_period_s, self._duration_s) if not no_track
                else 0.01)
        c = self.cfg
        wanted = [
            (self.gui_label, {"value": self._label, "disabled": True}),
            (self.gui_scale, {"min": c["deflection_scale_min"],
                              "max": c["deflection_scale_max"],
                              "step": c["deflection_scale_step"], "value": self._scale,
                              "disabled": False}),
            (self.gui_about, {"options": tuple(DEFLECTION_REFERENCES), "value": self._about,
                              "disabled": False}),
            (self.gui_mode, {"options": MODES, "value": self._mode, "disabled": False}),
            (self.gui_play, {"disabled": no_track}),
            (self.gui_time, {"min": 0.0, "max": self._duration_s if not no_track else 1.0,
                             "step": step if step > 0 else 0.01,
                             "precision": _slider_precision(step if step > 0 else 0.01),
                             "value": self._t_rel_s, "disabled": no_track}),
            (self.gui_speed, {"options": self._speeds, "value": self._speed,
                              "disabled": no_track}),
        ]
        for handle, props in wanted:
            for name, value in props.items():
                if name == "options":
                    if tuple(handle.options) != tuple(value):
                        handle.options = value
                elif getattr(handle, name) != value:
                    setattr(handle, name, value)
            if not handle.visible:
                handle.visible = True
        self._show_play_state()

    def _clip_scale(self, scale: float) -> float:
        c = self.cfg
        return min(max(scale, c["deflection_scale_min"]), c["deflection_scale_max"])

    # ---- what the controls do (the server's code or an authorized viewer) ---------------
    def _scale_from_gui(self, value) -> None:
        try:
            scale = float(value)
        except (TypeError, ValueError):
            scale = math.nan
        if math.isfinite(scale):
            self._scale = self._clip_scale(scale)
            self._draw(self.pose)
        self._show_state()

    def _about_from_gui(self, value) -> None:
        if value in DEFLECTION_REFERENCES:
            self._about = value
            self._draw(self.pose)
        self._show_state()

    def _mode_from_gui(self, mode: str) -> None:
        with contextlib.suppress(InputError):  # no track yet: the setter put it back
            self.mode = mode

    def _play_from_gui(self, _value) -> None:
        if self._playing:
            self.pause()
        elif self.track is not None:
            self.play()

    def _time_from_gui(self, t_rel_s) -> None:
        if self._mode == "playback" and self.track is not None:
            self._t_rel_s = min(max(float(t_rel_s), 0.0), self._duration_s)
            self._draw_track_time(self._t_rel_s)
        self._show_state()

    def _speed_from_gui(self, value) -> None:
        if value in self._speeds:
            self._speed = value
        self._show_state()

    def _show_play_state(self) -> None:
        self.gui_play.label = "Pause" if self._playing else "Play"
        self.gui_play.icon = viser.Icon.PLAYER_PAUSE if self._playing else viser.Icon.PLAYER_PLAY

    # ---- drawing ----------------------------------------------------------------------
    def _redraw(self) -> None:
        with self._lock:
            self._draw(self.pose)

    def _draw_track_time(self, t_rel_s: float) -> None:
        track = self.track
        self._draw(track.pose(track.index_at(track.t_s[0] + t_rel_s)))

    def _label_position(self, drawing: CarDrawing) -> np.ndarray:
        top = self._geometry.cabin_top_from_Bs()
        return drawing.frame.point(top + np.array([0.0, 0.0, self.cfg["label_above_cabin_m"]]))

    def _draw(self, pose: ScenePose) -> None:
        """Everything of one pose, computed first, then sent as one atomic batch."""
        with self._lock:
            geometry = self._geometry
            drawing = geometry.car(pose.sledge_q, pose.frame_q, self._scale, self._about)
            arrows = geometry.force_arrows(drawing, pose.forces_N)
            cabin_color = geometry.residual_color(pose.residual_mps2)
            shaft = geometry.shaft(pose.travel_m)
            with self.server.atomic():
                for box in shaft:  # the shaft's features only slide in z
                    if box.moves:
                        node = self.nodes[box.name]
                        node.position = box.pose.position_m
                        node.visible = box.visible
                for box in drawing.boxes:
                    node = self.nodes[box.name]
                    node.position = box.pose.position_m
                    node.wxyz = box.pose.wxyz
                for name, (point, _, _) in MARKERS.items():
                    if name.startswith("car/"):  # the rail points are fixed in O
                        self.nodes[name].position = drawing.points[point]
                for i, arrow in zip(ACTUATORS, arrows, strict=True):
                    self._draw_arrow(self.nodes[f"car/actuator{i}/force"], arrow)
                self.nodes["car/cabin"].color = cabin_color
                self.nodes["car/label"].position = self._label_position(drawing)
                self._syncing = True
                try:
                    self.gui_drawn_scale.value = round(drawing.scale, 1)
                finally:
                    self._syncing = False
            self.pose, self.drawing = pose, drawing
            self._last_draw_s = time.monotonic()

    def _draw_arrow(self, node, arrow) -> None:
        """Zero force: no arrow; an arrow shorter than the head gets a head half its
        length, so its tip still ends where the force's length says."""
        length = arrow.length_m
        node.visible = length > 0
        if length == 0:
            return
        node.points = np.array([[arrow.start_m, arrow.end_m]])
        node.head_length = min(self.cfg["force_arrow_head_length_m"], length / 2)
        key = "color_force_positive_rgb" if arrow.force_N > 0 else "color_force_negative_rgb"
        node.colors = np.array(self.cfg[key], dtype=np.uint8)

    # ---- the ticker ---------------------------------------------------------------------
    def _tick_loop(self) -> None:
        """At update_hz: advance a playing track, or draw a live pose that had to wait."""
        while not self._stop.wait(self.update_period_s):
            try:
                self._tick()
            except Exception:  # a bad frame must not stop the view
                log.exception("scene: drawing a frame failed")

    def _tick(self) -> None:
        with self._lock:
            now = time.monotonic()
            elapsed, self._last_tick_s = now - self._last_tick_s, now
            if self._mode == "playback" and self._playing:
                t = min(self._t_rel_s + elapsed * self.playback_speed, self._duration_s)
                if t >= self._duration_s:
                    self._playing = False
                self._t_rel_s = t
                self._draw_track_time(t)
                self._show_state()
            elif self._mode == "live" and self._pending is not None:
                pose, self._pending = self._pending, None
                self._draw(pose)
            if self._gui_differs(time.time() - self.update_period_s):
                self._show_state()

    def _gui_differs(self, before: float) -> bool:
        """Does a control show a value that is not the state's, set by a viewer before
        ``before`` (time.time())? A viewer's change that no callback saw: viser calls
        callbacks only for a client that has sent its camera. A newer one waits a tick:
        an authorized viewer's callback may not have run yet."""
        shown = ((self.gui_scale, self._scale), (self.gui_about, self._about),
                 (self.gui_mode, self._mode), (self.gui_speed, self._speed),
                 (self.gui_label, self._label))
        if self.track is not None:
            shown += ((self.gui_time, self._t_rel_s),)
        return any(h.value != v and h.update_timestamp < before for h, v in shown)
