"""``/api/recordings``: stored files, uploads, downloads, and the bus recorder."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Request, UploadFile
from fastapi.responses import FileResponse, Response
from pydantic import BaseModel, Field
from starlette.concurrency import run_in_threadpool

from twin.server.recordings import StoreConflictError, UploadTooLargeError, file_chunks
from twin.server.routes.common import (
    CONFLICT,
    INVALID,
    NOT_FOUND,
    UNAUTHORIZED,
    Authorized,
    ErrorBody,
    State,
    not_found,
)
from twin.server.routes.uploads import check_declared_size, too_large
from twin.server.state import DEFAULT_RECORD_KEYS

router = APIRouter(prefix="/api/recordings", tags=["recordings"])

TOO_LARGE = {413: {"description": "upload larger than [http] max_upload_bytes",
                   "model": ErrorBody}}


class StartRecording(BaseModel):
    name: str | None = Field(None, description="file name ending .mcap (default: by time)")
    keys: list[str] = Field(default_factory=lambda: list(DEFAULT_RECORD_KEYS),
                            min_length=1, description="zenoh key expressions to record")


@router.get("", summary="stored recordings")
def list_recordings(state=State) -> list[dict]:
    return state.recordings.list()


@router.post("", status_code=201, dependencies=[Authorized],
             responses=UNAUTHORIZED | INVALID | CONFLICT | TOO_LARGE,
             summary="upload a recording (MCAP, CSV interchange, EVA-625 export)")
async def upload_recording(request: Request, file: UploadFile, state=State) -> dict:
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


@router.get("/active", summary="the bus recorder's state")
def active_recording(state=State) -> dict:
    return state.recordings.status()


@router.post("/start", status_code=201, dependencies=[Authorized],
             responses=UNAUTHORIZED | INVALID | CONFLICT, summary="record the bus to MCAP")
def start_recording(body: StartRecording, state=State) -> dict:
    try:
        return state.recordings.start(state.session, body.name, body.keys)
    except StoreConflictError as exc:
        raise HTTPException(409, str(exc)) from None


@router.post("/stop", dependencies=[Authorized], responses=UNAUTHORIZED | CONFLICT,
             summary="stop the bus recorder; the file is finished")
def stop_recording(state=State) -> dict:
    try:
        return state.recordings.stop()
    except StoreConflictError as exc:
        raise HTTPException(409, str(exc)) from None


@router.get("/{name}", responses=NOT_FOUND | INVALID, summary="download a recording",
            response_class=FileResponse)
def download_recording(name: str, state=State):
    try:
        path = state.recordings.path(name)
    except KeyError:
        raise not_found("recording", name) from None
    return FileResponse(path, filename=path.name)


@router.delete("/{name}", status_code=204, dependencies=[Authorized],
               responses=UNAUTHORIZED | NOT_FOUND | INVALID | CONFLICT,
               summary="delete a recording")
def delete_recording(name: str, state=State) -> Response:
    try:
        state.recordings.delete(name)
    except KeyError:
        raise not_found("recording", name) from None
    except StoreConflictError as exc:
        raise HTTPException(409, str(exc)) from None
    return Response(status_code=204)
