"""``/api/health``, ``/api/cars`` (and a car's restart), ``/api/scene`` and the WebSocket
``/api/stream``."""

import asyncio
from typing import Literal

import numpy as np
from fastapi import APIRouter, HTTPException, Query, WebSocket, WebSocketDisconnect
from pydantic import BaseModel, Field

from twin.bus.keys import CarKeys
from twin.errors import InputError
from twin.server.live_hub import block_means
from twin.server.models import CarEntry, Health, Scene
from twin.server.request_limits import RequestLimits
from twin.server.routes.common import (
    BAD_BODY,
    CONFLICT,
    INVALID,
    NOT_FOUND,
    SERVER_ERROR,
    UNAUTHORIZED,
    Authorized,
    StateDep,
)

router = APIRouter(tags=["live"], responses=SERVER_ERROR)

AXES = ("ax", "ay", "az")
STREAM_BACKLOG_S = 2.0  # a new browser stream starts with this much history
CAR_APPEAR_WAIT_S = 10.0  # a stream may be opened for a car just before its data arrive


@router.get("/api/health", summary="is the server up, and is every part of it")
def health(state: StateDep) -> Health:
    """``status`` is ``ok`` only when every part is up; ``degraded`` while any is down,
    each named in ``reasons``: a car whose twin failed (``cars_failed``), the embedded
    emulator dead or restarting (``emulator``, ``emulator_restarts``,
    ``emulator_last_exit_code``), the bus session missing."""
    from twin import __version__
    sup = state.emulator
    return {**state.health(), "version": __version__, "uptime_s": round(state.uptime_s, 3),
            "viser_url": state.viser_url, "bus": state.session is not None,
            "emulator": state.emulator_status,
            "emulator_restarts": None if sup is None else sup.restarts,
            "emulator_last_exit_code": None if sup is None else sup.last_exit_code,
            "cars": len(state.hub.cars)}


@router.get("/api/cars", summary="cars on the bus and the twin's health for each")
def cars(state: StateDep) -> list[CarEntry]:
    """Health as ``twin live`` publishes it: latency, lag, bridged samples, drops; and
    ``status``: ``running``, or ``failed`` with the ``reason`` (the twin of that car
    stopped; a new parameter set or ``POST /api/cars/{car}/restart`` starts it again)."""
    return state.hub.entries()


@router.post("/api/cars/{tower}/{car}/restart", dependencies=[Authorized],
             responses=UNAUTHORIZED | NOT_FOUND, summary="start a car's twin again")
def restart_car(tower: str, car: str, state: StateDep) -> CarEntry:
    """Builds the car's twin (``tower/car``, as ``/api/cars`` names it) again on the
    parameter set in force and answers with its ``/api/cars`` entry (``status`` failed
    again, with the reason, if it cannot be built), after at most ``[supervision]
    car_restart_wait_s``."""
    base = f"multi/{tower}/{car}"
    if state.live is None or not state.live.has_car(base):
        other = state.hub.remote_entries().get(base)
        if other is not None:
            raise HTTPException(404, f"car '{tower}/{car}' is followed by worker "
                                     f"{other['worker']}, not by this server: restart it "
                                     f"there")
        raise HTTPException(404, f"no car '{tower}/{car}' on the bus")
    done = state.live.restart(base)
    done.wait(state.config["supervision"]["car_restart_wait_s"])
    return state.hub.local_entry(base)


def scene_choice(limits: RequestLimits) -> type[BaseModel]:
    """The body of ``POST /api/scene``; the scale within the 3D view's slider."""

    class SceneChoice(BaseModel):
        car: str | None = Field(None, description="tower/car shown in the 3D view")
        deflection_scale: float | None = Field(
            None, ge=limits.deflection_scale_min, le=limits.deflection_scale_max,
            description="drawn deflection / true deflection ([scene] "
                        "deflection_scale_min to deflection_scale_max)")
        recording: str | None = Field(None, max_length=limits.name_chars,
                                      description="an MCAP recording to play back: the "
                                                  "twin runs over it first")
        mode: Literal["live", "playback"] | None = Field(None,
                                                         description="live or playback")

    return SceneChoice


def scene_dict(state) -> dict:
    scene = state.scene.scene if state.scene is not None else None
    return {"viser_url": state.viser_url, "car": state.scene_car,
            "deflection_scale": state.deflection_scale,
            "mode": scene.mode if scene is not None else None,
            "recording": state.scene_recording}


@router.get("/api/scene", summary="where the 3D view is, and what it shows")
def scene(state: StateDep) -> Scene:
    return scene_dict(state)


def configured_router(limits: RequestLimits) -> APIRouter:
    """The routes whose request bounds come from the config in force."""
    out = APIRouter(tags=["live"], responses=SERVER_ERROR)
    SceneChoice = scene_choice(limits)

    @out.post("/api/scene", dependencies=[Authorized],
              responses=BAD_BODY | UNAUTHORIZED | NOT_FOUND | INVALID | CONFLICT,
              summary="choose what the 3D view shows: a live car or a recording, the scale")
    def set_scene(choice: SceneChoice, state: StateDep) -> Scene:
        return choose_scene(state, choice)

    return out


def choose_scene(state, choice) -> dict:
    if choice.recording is not None:
        load_recording(state, choice.recording, choice.car)
    elif choice.car is not None:
        try:
            state.hub.car(choice.car)
        except KeyError:
            raise HTTPException(404, f"no car {choice.car!r} on the bus") from None
        state.scene_car = CarKeys.parse(choice.car).name
    if choice.deflection_scale is not None:
        state.deflection_scale = choice.deflection_scale
    if choice.mode is not None:
        if state.scene is None:
            raise HTTPException(409, "the server runs without a 3D view (--no-viser)")
        state.scene.scene.mode = choice.mode  # InputError (422) without a recording
    return scene_dict(state)


def load_recording(state, name: str, car: str | None) -> None:
    """Run the twin over a stored MCAP recording and hand the 3D view its track."""
    from twin.live.offline import run_recording
    from twin.server.recordings import sniff_format
    from twin.server.scene_geometry import SceneTrack
    if state.scene is None:
        raise HTTPException(409, "the server runs without a 3D view (--no-viser)")
    try:
        path = state.recordings.path(name)
    except KeyError:
        raise HTTPException(404, f"no recording {name!r}") from None
    if sniff_format(path) != "mcap":
        raise HTTPException(422, f"{name}: playback needs an MCAP recording of the bus")
    run = run_recording(path, state.params.params, car)
    state.scene.scene.load_track(SceneTrack(run.t_s, run.sledge_q, run.frame_x[:, :3],
                                            run.forces_N, run.residual_rms_mps2,
                                            run.travel[:, 0]))
    state.scene_recording = name
    state.scene_car = run.car


@router.websocket("/api/stream")
async def stream(ws: WebSocket, car: str = Query(...),
                 rate_hz: float | None = Query(None, gt=0, le=1000)) -> None:
    """Measured and predicted cabin IMU specific force and the residual of one car,
    block means of ``decimation`` samples (``rate_hz``, default ``[live]
    stream_rate_hz``), about every ``[live] stream_period_s``. A page of another origin
    than the server's own (or one of ``[http] allowed_origins``) is refused before the
    handshake completes (HTTP 403); a car that is not ``tower/car`` is closed at once,
    one that has not appeared on the bus within ``CAR_APPEAR_WAIT_S`` then, both with
    code 4404 and the reason."""
    from twin.server.origins import origin_allowed
    state = ws.app.state.twin
    if not origin_allowed(ws.headers.get("origin"), ws.scope.get("server"),
                          state.config["http"].get("allowed_origins", [])):
        await ws.close(code=1008, reason="origin not allowed")  # before accept: HTTP 403
        return
    await ws.accept()
    if not _car_form_ok(car):
        await ws.close(code=4404, reason=f"no car {car[:60]!r}: a car is 'tower/car'")
        return
    period_s = state.config["live"]["stream_period_s"]
    buf = None
    for _ in range(int(CAR_APPEAR_WAIT_S / period_s)):
        try:
            buf = state.hub.car(car)
            break
        except KeyError:
            await asyncio.sleep(period_s)
    if buf is None:
        await ws.close(code=4404, reason=f"no car {car!r} on the bus")
        return
    rate_hz = rate_hz or state.config["live"]["stream_rate_hz"]
    decimation = max(1, int(round(buf.fs_hz / rate_hz)))
    cursor = max(0, buf.total - int(STREAM_BACKLOG_S * buf.fs_hz))
    dropped = 0
    try:
        while True:
            begin, t, measured, predicted, residual = buf.window(cursor)
            dropped += begin - cursor  # the ring moved past what this browser had read
            n = len(t) // decimation * decimation
            cursor = begin + n
            if n:
                await ws.send_json(stream_message(car, t[:n], measured[:n], predicted[:n],
                                                  residual[:n], decimation, dropped))
            await asyncio.sleep(period_s)
    except (WebSocketDisconnect, RuntimeError):
        return


def _car_form_ok(car: str) -> bool:
    """``tower/car`` (or a key base of it) with names the bus allows."""
    try:
        CarKeys.parse(car)
    except InputError:
        return False
    return True


def stream_message(car: str, t, measured, predicted, residual, decimation: int,
                   dropped: int) -> dict:
    m, p, r = (block_means(x.astype(float), decimation)
               for x in (measured, predicted, residual))
    return {"car": CarKeys.parse(car).name,
            "t_s": np.round(block_means(t, decimation), 6).tolist(),
            "measured_mps2": _axes(m), "predicted_mps2": _axes(p), "residual_mps2": _axes(r),
            "decimation": decimation, "dropped": dropped}


def _axes(x: np.ndarray) -> dict[str, list]:
    """Per axis, rounded to 1e-6 m/s^2; a non-finite value is null (JSON has no NaN)."""
    return {a: [v if np.isfinite(v) else None for v in x[:, k].round(6).tolist()]
            for k, a in enumerate(AXES)}
