"""Feeds the 3D view: the newest pose of the chosen car, ``[scene] update_hz`` times a
second while a browser is connected to it, on a thread of its own (a viser update never
waits on the twin, nor the twin on the browser)."""

from __future__ import annotations

import logging
import threading

log = logging.getLogger("twin.server.scene")


class SceneDriver:
    def __init__(self, server, state, scene_cfg: dict):
        from twin.server.scene import CarScene
        self.server = server
        self.state = state
        # the viewers' controls need the API token (twin.server.scene)
        self.scene = CarScene(server, state.params.params, scene_cfg, token=state.token)
        state.params.on_change(self.scene.set_params)
        self.period_s = 1.0 / scene_cfg["update_hz"]
        self.scene_label = None
        self.logged: set[str] = set()
        self.stop_event = threading.Event()
        self.thread = threading.Thread(target=self._run, name="twin-scene", daemon=True)
        self.thread.start()

    def _chosen_buffer(self):
        hub, state = self.state.hub, self.state
        if state.scene_car is None and hub.cars:
            state.scene_car = hub.car(next(iter(hub.cars))).car
        if state.scene_car is None:
            return None
        try:
            return hub.car(state.scene_car)
        except KeyError:
            return None

    def _run(self) -> None:
        from twin.server.scene_geometry import ScenePose
        last_t, applied_scale = None, None
        while not self.stop_event.wait(self.period_s):
            if not self.server.get_clients():
                # nobody sees the view: drawing a pose costs about 13 % of a core at
                # 30 Hz; a browser that connects gets the scene as last drawn, then the
                # newest pose a period later
                continue
            buf = self._chosen_buffer()
            pose = None if buf is None else buf.pose
            if pose is None or pose.t_s == last_t:
                continue
            last_t = pose.t_s
            try:
                if self.state.deflection_scale != applied_scale:  # an API request changed it
                    applied_scale = self.scene.set_deflection_scale(self.state.deflection_scale)
                else:  # or the slider in the 3D view did: the API reports what is drawn
                    applied_scale = self.state.deflection_scale = self.scene.deflection_scale
                if self.scene_label != self.state.scene_car:
                    self.scene_label = self.state.scene_car
                    self.scene.set_car_label(self.scene_label)
                self.scene.show(ScenePose(t_s=pose.t_s, travel_m=float(pose.travel[0]),
                                          sledge_q=pose.sledge_q, frame_q=pose.x[:3],
                                          forces_N=pose.forces_N,
                                          residual_mps2=pose.residual_mps2))
            except Exception as exc:  # a drawing error must not stop the live view for good
                reason = f"{type(exc).__name__}: {exc}"
                if reason not in self.logged:  # once per reason, not 30 times a second
                    self.logged.add(reason)
                    log.exception("3D view update failed (logged once)")

    def close(self) -> None:
        self.stop_event.set()
        self.thread.join(timeout=2)
        self.scene.close()
        self.server.stop()
