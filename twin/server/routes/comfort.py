"""``/api/comfort``: ISO 18738-1 / VDI 2057 ride quality of a live car or a recording."""

import json
import tempfile
from pathlib import Path

from fastapi import APIRouter, HTTPException, Query, Request
from starlette.concurrency import run_in_threadpool

from twin.comfort.config import load_config
from twin.comfort.report import analyse
from twin.comfort.sources import CabinSignals, read_cabin
from twin.errors import InputError
from twin.server.models import ComfortReport
from twin.server.recordings import (
    UploadTooLargeError,
    check_name,
    check_signals,
    file_chunks,
    user_error,
    write_limited,
)
from twin.server.request_limits import RequestLimits
from twin.server.routes.common import (
    BAD_BODY,
    INVALID,
    NOT_FOUND,
    SERVER_ERROR,
    TOO_LARGE,
    UNAUTHORIZED,
    UNSUPPORTED,
    Authorized,
    StateDep,
    not_found,
)
from twin.server.routes.uploads import check_declared_size, too_large

PREFIX, TAGS = "/api/comfort", ["comfort"]
router = APIRouter(prefix=PREFIX, tags=TAGS, responses=SERVER_ERROR)

_CONFIG = load_config()

COMFORT_BODY = {"requestBody": {"required": True, "content": {
    "multipart/form-data": {"schema": {
        "type": "object", "required": ["file"],
        "properties": {"file": {"type": "string", "format": "binary",
                                "description": "CSV interchange, EVA-625 EVIMP1 export, "
                                               "or plain t,ax,ay,az"}}}},
    "application/json": {"schema": {
        "type": "object", "required": ["recording"],
        "properties": {"recording": {"type": "string",
                                     "description": "name of a stored recording"}}}}}}}


def live_signals(state, car: str, window_s: float) -> CabinSignals:
    """The last ``window_s`` of a car's measured cabin acceleration, gravity off z."""
    try:
        buf = state.hub.car(car)
    except KeyError:
        raise not_found("car", car) from None
    t, measured, _, _ = buf.last_seconds(window_s)
    need = _CONFIG["input"]["min_samples"]
    if len(t) < need:
        raise InputError(f"car {car}: {len(t)} sample(s) so far, need {need}")
    a = measured.astype(float)
    g = _CONFIG["input"]["standard_gravity_mps2"]
    return CabinSignals(a[:, 0], a[:, 1], a[:, 2] - g, buf.fs_hz, float(t[0]),
                        f"live {buf.car}", "live")


def report(signals: CabinSignals) -> dict:
    """The ``twin comfort --json`` object, with the VDI 2057 band limits it was rated by."""
    out = analyse(signals, _CONFIG, "auto").to_dict()
    out["vdi2057"] = dict(_CONFIG["vdi2057"])
    return out


def configured_router(limits: RequestLimits) -> APIRouter:
    """The routes whose request bounds come from the config in force."""
    out = APIRouter(prefix=PREFIX, tags=TAGS, responses=SERVER_ERROR)

    @out.get("", responses=NOT_FOUND | INVALID, summary="comfort of a live car")
    def live_comfort(state: StateDep, car: str = Query(..., examples=["rottweil/car1"]),
                     window_s: float = Query(min(30.0, limits.window_max_s), gt=0,
                                             le=limits.window_max_s,
                                             description="the last this many seconds "
                                                         "(s), at most what the server "
                                                         "buffers ([live] buffer_s)")
                     ) -> ComfortReport:
        """The ``twin comfort --json`` object over the car's last ``window_s`` seconds."""
        return report(live_signals(state, car, window_s))

    return out


@router.post("", dependencies=[Authorized], openapi_extra=COMFORT_BODY,
             responses=BAD_BODY | UNAUTHORIZED | NOT_FOUND | INVALID | TOO_LARGE
             | UNSUPPORTED, summary="comfort of an uploaded file or a stored recording")
async def file_comfort(request: Request, state: StateDep) -> ComfortReport:
    kind = request.headers.get("content-type", "")
    if kind.startswith("application/json"):
        try:
            body = json.loads(await request.body())
            name = body["recording"]
        except (ValueError, KeyError, TypeError):
            raise InputError("body: expected {\"recording\": \"<name>\"}") from None
        if not isinstance(name, str):
            raise InputError("recording: expected a name (string)")
        try:
            path = state.recordings.path(name)
        except KeyError:
            raise not_found("recording", name) from None
        return await run_in_threadpool(recording_report, path, name,
                                       state.recordings.limits)
    if not kind.startswith("multipart/form-data"):
        raise HTTPException(415, "send multipart/form-data with a 'file' field, or JSON "
                                 "{\"recording\": name}")
    check_declared_size(request, state.recordings.max_upload_bytes)
    form = await request.form()
    upload = form.get("file")
    if upload is None or isinstance(upload, str):
        raise InputError("form: missing the 'file' field (a file upload)")
    limits = state.recordings.limits
    name = check_name(upload.filename or "upload", limits, what="file name", stored=False)
    with tempfile.TemporaryDirectory() as tmp:
        # a name of ours on disk; errors name the file as the user knows it
        path = Path(tmp) / "upload"
        limit = state.recordings.max_upload_bytes
        try:
            await run_in_threadpool(write_limited, file_chunks(upload.file), path, limit,
                                    name)
        except UploadTooLargeError:
            raise too_large(limit) from None
        return await run_in_threadpool(file_report, path, name, limits)


def file_report(path: Path, name: str, limits: dict) -> dict:
    """The report of a file at ``path`` that the user knows as ``name`` (errors say
    ``name``), after the checks of a stored recording (sampling rate, duration)."""
    return _checked_report(lambda: read_cabin(path, _CONFIG["input"]), path, name, limits)


def _checked_report(read, path: Path, name: str, limits: dict) -> dict:
    try:
        signals = read()
        check_signals(signals, limits, name)
    except InputError as exc:  # say the name the user knows, not our stored path
        raise user_error(exc, path, name) from None
    out = report(signals)
    out["source"] = name
    return out


def recording_report(path: Path, name: str, limits: dict) -> dict:
    from twin.server.recordings import sniff_format
    try:
        fmt = sniff_format(path)
    except InputError as exc:
        raise user_error(exc, path, name) from None
    if fmt != "mcap":
        return file_report(path, name, limits)
    from twin.comfort.sources import interchange_cabin
    from twin.interchange import Recording
    from twin.record.csv_io import aligned_columns

    def read():
        aligned = aligned_columns(path)
        return interchange_cabin(Recording(aligned.columns, str(path)), _CONFIG["input"])
    return _checked_report(read, path, name, limits)

