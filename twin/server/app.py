"""The FastAPI application: REST API under ``/api``, the dashboard at ``/``.

Build it with :func:`create_app` from a :class:`~twin.server.state.ServerState`; the
routes live in :mod:`twin.server.routes` by area. Bad input of any kind
(:class:`~twin.errors.InputError`) answers 422 with the reason; mutating endpoints need
the bearer token (:func:`twin.server.routes.common.require_token`).

Every error answers an RFC 9457 problem (``application/problem+json``, one shape for all:
:mod:`twin.server.problem`), every success a response model (:mod:`twin.server.models`);
request fields are bounded by the config in force (:mod:`twin.server.request_limits`), so
the OpenAPI schema states what the server enforces. ``/docs`` and ``/redoc`` load their
scripts from the web folder (:mod:`twin.server.docs`).
"""

from __future__ import annotations

from fastapi import FastAPI
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from twin.resources import web_dir
from twin.server.docs import install_docs
from twin.server.problem import document_problems, install_problem_handlers
from twin.server.request_limits import request_limits
from twin.server.state import ServerState

API_DESCRIPTION = """
The digital twin of the MULTI car: parameter versions, the linearized model, stepped-sine
identification runs, ride comfort (ISO 18738-1, VDI 2057), recordings, the live cars and
the sim-to-real gap diagnosis.

SI units throughout; every field names its unit. Mutating requests (POST, PUT, DELETE)
need `Authorization: Bearer <token>` (printed by `twin serve` at start).

Every error is an RFC 9457 problem (`application/problem+json`): `type`, `title`,
`status`, `detail` (what went wrong and where), `instance` (the path), plus `errors` (the
list of `{loc, msg, type}`) for request validation and `error_id` (its line in the server
log) for a 500.

Not in the operations below: the WebSocket `/api/stream?car=tower/car&rate_hz=50`
(measured and predicted cabin IMU specific force and the residual of one car, m/s^2).
"""

STATIC_URL = "/static"  # the web folder: the dashboard's files and the docs' scripts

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


def create_app(state: ServerState) -> FastAPI:
    from twin import __version__
    from twin.server.routes import comfort, gap, ident, live, model, params, recordings

    app = FastAPI(title="MULTI digital twin", version=__version__,
                  description=API_DESCRIPTION, openapi_tags=TAGS, docs_url=None,
                  redoc_url=None)
    app.state.twin = state
    app.state.gap = gap.GapService()

    state.recordings.limits = state.config.get("uploads", state.recordings.limits)
    install_problem_handlers(app)
    document_problems(app)

    limits = request_limits(state)  # after the upload limits: a name's length is one
    for module in (live, params, model, ident, comfort, recordings, gap):
        app.include_router(module.router)
        if hasattr(module, "configured_router"):
            app.include_router(module.configured_router(limits))

    web = web_dir()
    install_docs(app, STATIC_URL)
    if (web / "index.html").is_file():
        app.mount(STATIC_URL, StaticFiles(directory=web), name="static")

        @app.get("/", include_in_schema=False)
        async def dashboard() -> FileResponse:
            return FileResponse(web / "index.html")
    return app
