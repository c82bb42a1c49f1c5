"""The FastAPI application: REST API under ``/api``, the dashboard at ``/``.

Build it with :func:`create_app` from a :class:`~twin.server.state.ServerState`; the
routes live in :mod:`twin.server.routes` by area. Bad input of any kind
(:class:`~twin.errors.InputError`) answers 422 with the reason; mutating endpoints need
the bearer token (:func:`twin.server.routes.common.require_token`).
"""

from __future__ import annotations

import os
from pathlib import Path

from fastapi import FastAPI, Request
from fastapi.responses import FileResponse, JSONResponse
from fastapi.staticfiles import StaticFiles

from twin.errors import InputError
from twin.params import REPO_ROOT
from twin.server.state import ServerState

API_DESCRIPTION = """
The digital twin of the MULTI car: parameter versions, the linearized model, stepped-sine
identification runs, ride comfort (ISO 18738-1, VDI 2057), recordings, the live cars and
the sim-to-real gap diagnosis.

SI units throughout; every field names its unit. Mutating requests (POST, PUT, DELETE)
need `Authorization: Bearer <token>` (printed by `twin serve` at start).
"""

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

    @app.exception_handler(InputError)
    async def input_error(request: Request, exc: InputError) -> JSONResponse:
        return JSONResponse(status_code=422, content={"detail": str(exc)})

    for module in (live, params, model, ident, comfort, recordings, gap):
        app.include_router(module.router)

    web = web_dir()
    if (web / "index.html").is_file():
        app.mount("/static", StaticFiles(directory=web), name="static")

        @app.get("/", include_in_schema=False)
        async def dashboard() -> FileResponse:
            return FileResponse(web / "index.html")
    return app
