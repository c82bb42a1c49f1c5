"""``/api/gap``: sim-to-real gap diagnosis (:mod:`twin.gap`) of a stored recording or of a
live car's last window, one at a time, and the last result.

A diagnosis is CPU bound (seconds to about a minute): it runs in a worker thread, and a
second request while one runs gets 409 rather than queueing behind it (two would only
halve each other's speed on the server that also runs the live twin).

The last result is kept in a file (``<data_dir>/state/gap_last.json`` under ``twin
serve``, written atomically), so ``GET /api/gap/last`` still answers after a restart.
"""

import logging
import threading
import time
from typing import Annotated

from fastapi import APIRouter, Body, HTTPException, Request
from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag
from starlette.concurrency import run_in_threadpool

from twin.errors import InputError
from twin.jsonsafe import json_safe
from twin.server.models import GapResult, GapStatus
from twin.server.persist import read_json, write_json
from twin.server.request_limits import RequestLimits
from twin.server.routes.common import (
    BAD_BODY,
    BUSY,
    INVALID,
    NOT_FOUND,
    SERVER_ERROR,
    UNAUTHORIZED,
    Authorized,
    StateDep,
    not_found,
)
from twin.server.timestamps import utc_iso

PREFIX, TAGS = "/api/gap", ["gap"]
router = APIRouter(prefix=PREFIX, tags=TAGS, responses=SERVER_ERROR)
log = logging.getLogger("twin.server")


SHAPES = "give either {\"recording\": name} or {\"live\": {\"car\": \"tower/car\", " \
    "\"window_s\": s}}"


def _shape(body) -> str | None:
    """Which of the two bodies this is (None: neither, or both)."""
    if isinstance(body, dict):
        keys = {"recording", "live"} & set(body)
        return keys.pop() if len(keys) == 1 else None
    if isinstance(body, BaseModel):
        return "live" if "live" in type(body).model_fields else "recording"
    return None


def gap_request(limits: RequestLimits):
    """The body of ``POST /api/gap``: a stored recording or a live car's window, bounded
    by the config in force (a name's length, what the server buffers)."""

    class RecordingSource(BaseModel):
        """Diagnose a stored recording (MCAP of the bus, or a CSV interchange file with
        the cabin and sledge IMUs, forces and travel)."""

        model_config = ConfigDict(extra="forbid")
        recording: str = Field(description="name of a stored recording (GET "
                                           "/api/recordings), at most [uploads] "
                                           "max_name_chars", min_length=1,
                               max_length=limits.name_chars, examples=["ride.mcap"])
        car: str | None = Field(None, max_length=200, examples=["rottweil/car1"],
                                description="tower/car, for an MCAP recording of several "
                                            "cars")

    class LiveWindow(BaseModel):
        model_config = ConfigDict(extra="forbid")
        car: str = Field(description="tower/car as GET /api/cars lists it", min_length=1,
                         max_length=200, examples=["rottweil/car1"])
        window_s: float = Field(min(120.0, limits.window_max_s), gt=0,
                                le=limits.window_max_s,
                                description="the last this many seconds of sensor time "
                                            "(s), at most what the server buffers ([live] "
                                            "buffer_s)")

    class LiveSource(BaseModel):
        """Diagnose the last ``window_s`` seconds the live twin of a car has buffered."""

        model_config = ConfigDict(extra="forbid")
        live: LiveWindow

    return Annotated[
        Annotated[RecordingSource, Tag("recording")] | Annotated[LiveSource, Tag("live")],
        Discriminator(_shape, custom_error_type="gap_body", custom_error_message=SHAPES),
        Body(description=SHAPES, openapi_examples={
            "recording": {"summary": "a stored recording",
                          "value": {"recording": "ride.mcap"}},
            "live": {"summary": "a live car's last two minutes",
                     "value": {"live": {"car": "rottweil/car1", "window_s": 120}}}})]


class GapService:
    """One diagnosis at a time and the last result, for one app; ``path``: the file the
    last result is kept in over a restart (None: in memory only)."""

    def __init__(self, path=None):
        self.lock = threading.Lock()
        self.running: dict | None = None  # what runs and since when (monotonic)
        self.path = path
        self.last: dict | None = None
        if path is not None:
            doc = read_json(path, "the last gap diagnosis")
            if isinstance(doc, dict) and isinstance(doc.get("server"), dict):
                self.last = doc
            elif doc is not None:
                log.warning("%s: not a gap diagnosis of this server: skipped", path)

    def remember(self, result: dict) -> None:
        """The last result, and so after a restart (a failed write is logged)."""
        self.last = result
        if self.path is not None:
            try:
                write_json(self.path, result)
            except (OSError, TypeError, ValueError) as exc:
                log.error("%s: the last gap diagnosis is not kept on disk (%s)", self.path,
                          exc)

    def begin(self, what: dict) -> None:
        """Claim the single slot or raise 409 (never waits)."""
        if not self.lock.acquire(blocking=False):
            now = self.running or {}
            since = time.monotonic() - now.get("started", time.monotonic())
            raise HTTPException(409, f"a gap diagnosis ({describe(now.get('request', {}))}) "
                                     f"is running for {since:.0f} s: wait for its result "
                                     f"(GET /api/gap/last) and try again")
        self.running = {"request": what, "started": time.monotonic(),
                        "started_utc": utc_iso()}

    def end(self) -> None:
        self.running = None
        self.lock.release()

    def status(self) -> dict:
        now = self.running
        if now is None:
            return {"running": False, "last": None if self.last is None else {
                "source": self.last.get("source"), "verdict": self.last.get("verdict"),
                "finished_utc": self.last["server"]["finished_utc"]}}
        return {"running": True, "request": now["request"], "started_utc": now["started_utc"],
                "elapsed_s": round(time.monotonic() - now["started"], 3)}


def service(request: Request) -> GapService:
    return request.app.state.gap


def describe(what: dict) -> str:
    if "recording" in what:
        return f"recording {what['recording']}"
    if "live" in what:
        return f"live {what['live'].get('car')}, last {what['live'].get('window_s')} s"
    return "?"


def configured_router(limits: RequestLimits) -> APIRouter:
    """The routes whose request bounds come from the config in force."""
    out = APIRouter(prefix=PREFIX, tags=TAGS, responses=SERVER_ERROR)
    GapRequest = gap_request(limits)

    @out.post("", dependencies=[Authorized],
              responses=BAD_BODY | UNAUTHORIZED | NOT_FOUND | INVALID | BUSY,
              summary="diagnose the gap between twin and car")
    async def post_gap(body: GapRequest, request: Request, state: StateDep) -> GapResult:
        """Which unmodelled effect (parameter error, structural mode, delay, sensor
        misalignment, force ripple, actuator lag, bearing nonlinearity, friction) best
        explains where the measured cabin IMU departs from the twin, with the gap map
        (axis x frequency band), the ranking of candidate effects, the gap before and
        after the best one, and decimated signals. Runs with the parameter set in force;
        takes seconds to about a minute. Data the diagnosis cannot use (too short,
        streams missing) is refused with 422."""
        return await diagnose_request(body, request, state)

    return out


async def diagnose_request(body, request: Request, state) -> dict:
    svc = service(request)
    what = body.model_dump(exclude_none=True)
    version = state.params.current
    # resolve the source before claiming the slot: an unknown name is a quick 404
    if _shape(body) == "recording":
        try:
            path = state.recordings.path(body.recording)  # InputError on a bad name
        except KeyError:
            raise not_found("recording", body.recording) from None
        source = ("recording", path, body.recording, body.car)
    else:
        try:
            buf = state.hub.car(body.live.car)
        except KeyError:
            raise not_found("car", body.live.car) from None
        if buf.remote:
            raise HTTPException(422, f"car {body.live.car!r} is followed by another twin "
                                     "worker, whose inputs stay there: record it (POST "
                                     "/api/recordings) and diagnose the recording")
        source = ("live", buf, body.live.window_s, None)
    svc.begin(what)
    job = {"started": False}
    try:
        # the slot is freed by the worker, so a client that goes away cannot free it
        # while its diagnosis still occupies a core
        result = await run_in_threadpool(_diagnose_and_end, svc, job, source, version)
    except BaseException:
        if not job["started"]:  # cancelled before the worker took it: it never will
            svc.end()
        raise
    result["server"] = {"params_version": version.number, "request": what,
                        "finished_utc": utc_iso()}
    await run_in_threadpool(svc.remember, result)
    return result


def _diagnose_and_end(svc: GapService, job: dict, source: tuple, version) -> dict:
    job["started"] = True
    try:
        return diagnose_source(source, version.params)
    finally:
        svc.end()


def diagnose_source(source: tuple, params) -> dict:
    from twin.gap import diagnose
    kind, where, arg, car = source
    if kind == "recording":
        from twin.gap.data import read_gap_data
        try:
            data = read_gap_data(where, car=car)
        except InputError as exc:  # name the recording as the user knows it
            raise InputError(str(exc).replace(str(where), arg)) from None
        data.source = arg
    else:
        data = where.gap_data(arg)
        if len(data.t_s) < 2:
            raise InputError(f"car {where.car}: {len(data.t_s)} sample(s) "
                             f"buffered so far")
    started = time.monotonic()
    out = json_safe(diagnose(data, params).to_dict())
    log.info("gap diagnosis of %s: %s in %.1f s", data.source, out.get("verdict"),
             time.monotonic() - started)
    return out


@router.get("/last", responses=NOT_FOUND, summary="the last diagnosis this server made")
def last_gap(request: Request) -> GapResult:
    """The object ``POST /api/gap`` answered last (kept over a restart)."""
    last = service(request).last
    if last is None:
        raise HTTPException(404, "no gap diagnosis yet: POST /api/gap")
    return last


@router.get("/status", summary="whether a diagnosis is running",
            response_model_exclude_unset=True)
def gap_status(request: Request) -> GapStatus:
    """``running``; while one runs its ``request``, ``started_utc`` and ``elapsed_s`` (s);
    else the ``last`` result's source, verdict and time."""
    return service(request).status()
