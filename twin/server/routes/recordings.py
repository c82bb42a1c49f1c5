"""``/api/recordings``: stored files, uploads, downloads, and the bus recorder."""

from fastapi import APIRouter, HTTPException, Request, UploadFile
from fastapi.responses import FileResponse, Response
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool

from twin.server.models import RecorderStatus, RecordingDone, RecordingInfo
from twin.server.recordings import StoreConflictError, UploadTooLargeError, file_chunks
from twin.server.request_limits import RequestLimits
from twin.server.routes.common import (
    BAD_BODY,
    CONFLICT,
    INVALID,
    NOT_FOUND,
    SERVER_ERROR,
    TOO_LARGE,
    UNAUTHORIZED,
    Authorized,
    StateDep,
    not_found,
)
from twin.server.routes.uploads import check_declared_size, too_large
from twin.server.state import DEFAULT_RECORD_KEYS

PREFIX, TAGS = "/api/recordings", ["recordings"]
router = APIRouter(prefix=PREFIX, tags=TAGS, responses=SERVER_ERROR)

# a download's media type by the stored file's suffix (twin.server.recordings.SUFFIXES)
MEDIA_TYPES = {".mcap": "application/vnd.mcap", ".csv": "text/csv", ".txt": "text/plain"}
DOWNLOAD = {200: {"description": "the file, as an attachment with its name",
                  "content": {t: {"schema": {"type": "string", "format": "binary"}}
                              for t in dict.fromkeys(MEDIA_TYPES.values())}}}


@router.get("", summary="stored recordings")
def list_recordings(state: StateDep) -> list[RecordingInfo]:
    return state.recordings.list()


@router.post("", status_code=201, dependencies=[Authorized],
             responses=BAD_BODY | UNAUTHORIZED | INVALID | CONFLICT | TOO_LARGE,
             summary="upload a recording (MCAP, CSV interchange, EVA-625 export)")
async def upload_recording(request: Request, file: UploadFile,
                           state: StateDep) -> RecordingInfo:
    """Checked whole (read as its format) before it is kept; a bad file is refused
    (422, saying where) and nothing stored changes."""
    store = state.recordings
    check_declared_size(request, store.max_upload_bytes)
    name = file.filename or ""
    try:
        return await run_in_threadpool(store.save_upload, name, file_chunks(file.file))
    except UploadTooLargeError:
        raise too_large(store.max_upload_bytes) from None
    except StoreConflictError as exc:
        raise HTTPException(409, str(exc)) from None


@router.get("/active", summary="the bus recorder's state",
            response_model_exclude_unset=True)
def active_recording(state: StateDep) -> RecorderStatus:
    return state.recordings.status()


@router.post("/stop", dependencies=[Authorized], responses=UNAUTHORIZED | CONFLICT,
             summary="stop the bus recorder; the file is finished")
def stop_recording(state: StateDep) -> RecordingDone:
    try:
        return state.recordings.stop()
    except StoreConflictError as exc:
        raise HTTPException(409, str(exc)) from None


@router.get("/{name}", responses=DOWNLOAD | NOT_FOUND | INVALID,
            summary="download a recording", response_class=FileResponse)
def download_recording(name: str, state: StateDep) -> FileResponse:
    try:
        path = state.recordings.path(name)
    except KeyError:
        raise not_found("recording", name) from None
    return FileResponse(path, filename=path.name,
                        media_type=MEDIA_TYPES.get(path.suffix.lower()))


@router.delete("/{name}", status_code=204, dependencies=[Authorized],
               responses=UNAUTHORIZED | NOT_FOUND | INVALID | CONFLICT,
               summary="delete a recording")
def delete_recording(name: str, state: StateDep) -> Response:
    try:
        state.recordings.delete(name)
    except KeyError:
        raise not_found("recording", name) from None
    except StoreConflictError as exc:
        raise HTTPException(409, str(exc)) from None
    return Response(status_code=204)


def start_recording_body(limits: RequestLimits) -> type[BaseModel]:
    class StartRecording(BaseModel):
        name: str | None = Field(None, max_length=limits.name_chars,
                                 description="file name ending .mcap (default: by time), "
                                             "at most [uploads] max_name_chars")
        keys: list[str] = Field(default_factory=lambda: list(DEFAULT_RECORD_KEYS),
                                min_length=1, description="zenoh key expressions to record")

    return StartRecording


def configured_router(limits: RequestLimits) -> APIRouter:
    """The routes whose request bounds come from the config in force."""
    out = APIRouter(prefix=PREFIX, tags=TAGS, responses=SERVER_ERROR)
    StartRecording = start_recording_body(limits)

    @out.post("/start", status_code=201, dependencies=[Authorized],
              responses=BAD_BODY | UNAUTHORIZED | INVALID | CONFLICT,
              summary="record the bus to MCAP",
              response_model_exclude_unset=True)
    def start_recording(body: StartRecording, state: StateDep) -> RecorderStatus:
        try:
            return state.recordings.start(state.session, body.name, body.keys)
        except StoreConflictError as exc:
            raise HTTPException(409, str(exc)) from None

    return out
