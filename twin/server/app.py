"""The FastAPI application: REST API under ``/api``, the dashboard at ``/``.

Build it with :func:`create_app` from a :class:`~twin.server.state.ServerState`; the
routes live in :mod:`twin.server.routes` by area. Bad input of any kind
(:class:`~twin.errors.InputError`) answers 422 with the reason; mutating endpoints need
the bearer token (:func:`twin.server.routes.common.require_token`).

Every error answers JSON of one shape (:data:`ERROR_SHAPE`, in the API description too)::

    {"detail": "<what went wrong and where, for a person>",   # always a string
     "status": 422,                                           # the HTTP status again
     "errors": [{"loc": ["body", "amplitude_N"], "msg": "...", "type": "..."}],
                                                  # request validation only
     "error_id": "3f9c0a1e"}                      # 500 only: the line in the server log

``detail`` is what FastAPI answers for its own errors (HTTPException, our InputError
422s), so clients that read it keep working; request validation (FastAPI answered a
list in ``detail``) now joins its messages into the string and keeps the list in
``errors``. An exception nobody expected answers 500 ``{"detail": "internal error
(logged)", "error_id": ...}``: the traceback goes to the server's log under that id,
nothing of it (no path, no message) to the client.
"""

from __future__ import annotations

import logging
import os
import secrets
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from twin.errors import InputError
from twin.params import REPO_ROOT
from twin.server.state import ServerState

API_DESCRIPTION = """
The digital twin of the MULTI car: parameter versions, the linearized model, stepped-sine
identification runs, ride comfort (ISO 18738-1, VDI 2057), recordings, the live cars and
the sim-to-real gap diagnosis.

SI units throughout; every field names its unit. Mutating requests (POST, PUT, DELETE)
need `Authorization: Bearer <token>` (printed by `twin serve` at start).

Every error is JSON of one shape: `{"detail": "<what and where>", "status": <code>}`,
plus `errors` (the list of `{loc, msg, type}`) for request validation and `error_id`
(its line in the server log) for a 500.
"""

log = logging.getLogger("twin.server")

ERROR_SHAPE = {"detail": "str, always", "status": "int, the HTTP status",
               "errors": "list of {loc, msg, type}: request validation only",
               "error_id": "str: 500 only, the id of the traceback in the server log"}

TAGS = [
    {"name": "parameters", "description": "The parameter set in force and its versions."},
    {"name": "model", "description": "Modes and frequency responses of the linearized twin."},
    {"name": "identification", "description": "Stepped-sine runs and the gray-box fit."},
    {"name": "comfort", "description": "Ride quality of a live car or a recording."},
    {"name": "recordings", "description": "Stored recordings, uploads, the bus recorder."},
    {"name": "live", "description": "Cars on the bus, their health, the browser stream."},
    {"name": "gap", "description": "Sim-to-real gap diagnosis of a recording or a live car: "
                                   "which unmodelled effect explains the residual."},
]


def web_dir() -> Path:
    """The dashboard's static files (``$TWIN_WEB_DIR`` or ``web/`` of the repository)."""
    return Path(os.environ.get("TWIN_WEB_DIR", REPO_ROOT / "web"))


def create_app(state: ServerState) -> FastAPI:
    from twin import __version__
    from twin.server.routes import comfort, gap, ident, live, model, params, recordings

    app = FastAPI(title="MULTI digital twin", version=__version__,
                  description=API_DESCRIPTION, openapi_tags=TAGS)
    app.state.twin = state
    app.state.gap = gap.GapService()

    state.recordings.limits = state.config.get("uploads", state.recordings.limits)
    install_error_handlers(app)
    document_error_shape(app)

    for module in (live, params, model, ident, comfort, recordings, gap):
        app.include_router(module.router)

    web = web_dir()
    if (web / "index.html").is_file():
        app.mount("/static", StaticFiles(directory=web), name="static")

        @app.get("/", include_in_schema=False)
        async def dashboard() -> FileResponse:
            return FileResponse(web / "index.html")
    return app


def error_response(status: int, detail: str, headers=None, **extra) -> JSONResponse:
    """The one shape of every error answer (see the module docstring)."""
    return JSONResponse(status_code=status, headers=headers,
                        content={"detail": detail, "status": status, **extra})


def _validation_text(errors: list[dict]) -> str:
    parts = []
    for e in errors:
        loc = ".".join(str(p) for p in e.get("loc", ()))
        parts.append(f"{loc}: {e.get('msg', 'invalid')}" if loc else str(e.get("msg")))
    return "; ".join(parts) or "invalid request"


def install_error_handlers(app: FastAPI) -> None:
    """InputError 422, HTTPException, request validation 422 and anything unexpected
    500, all in the shape of :func:`error_response`."""

    @app.exception_handler(InputError)
    async def input_error(request: Request, exc: InputError) -> JSONResponse:
        return error_response(422, str(exc))

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        return error_response(exc.status_code, detail, getattr(exc, "headers", None))

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        # the input echoed back may be a whole upload: loc, msg and type say enough
        errors = [{"loc": list(e.get("loc", ())), "msg": str(e.get("msg", "")),
                   "type": str(e.get("type", ""))} for e in exc.errors()]
        return error_response(422, _validation_text(errors), errors=errors)

    @app.exception_handler(Exception)
    async def internal_error(request: Request, exc: Exception) -> JSONResponse:
        error_id = secrets.token_hex(4)
        log.error("internal error %s on %s %s", error_id, request.method, request.url.path,
                  exc_info=exc)
        return error_response(500, "internal error (logged)", error_id=error_id)


def document_error_shape(app: FastAPI) -> None:
    """The OpenAPI schema says what validation errors answer now: FastAPI documents its
    own ``HTTPValidationError`` (``detail`` a list) on every route with parameters."""
    from twin.server.routes.common import ErrorBody
    build = app.openapi

    def openapi() -> dict:
        schema = build()  # FastAPI keeps it: patched once, in place
        schemas = schema.get("components", {}).get("schemas", {})
        if "HTTPValidationError" in schemas:
            schemas["HTTPValidationError"] = {**ErrorBody.model_json_schema(),
                                              "title": "HTTPValidationError"}
        return schema

    app.openapi = openapi

