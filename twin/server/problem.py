"""Every error of the API as an RFC 9457 problem (``application/problem+json``).

One shape for all of them, whoever raised the error::

    {"type": "about:blank",            # no problem types of our own: the status says it
     "title": "Unprocessable Content", # the status's phrase
     "status": 422,
     "detail": "<what went wrong and where, for a person>",
     "instance": "/api/ident/runs",    # the path asked for
     "errors": [{"loc": ["body", "amplitude_N"], "msg": "...", "type": "..."}],
                                       # request validation only
     "error_id": "3f9c0a1e"}           # 500 only: the line in the server log

:func:`install_problem_handlers` answers so for :class:`HTTPException`, request
validation, :class:`~twin.errors.InputError` (422) and any exception nobody expected
(500: the traceback goes to the server's log under ``error_id``, nothing of it to the
client). :func:`document_problems` makes the OpenAPI schema say the same.
"""

from __future__ import annotations

import logging
import secrets
from http import HTTPStatus
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, Field
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.routing import Match

from twin.errors import InputError

log = logging.getLogger("twin.server")

MEDIA_TYPE = "application/problem+json"


class ValidationItem(BaseModel):
    """One thing wrong in a request, as FastAPI's validation names it."""

    loc: list[str | int] = Field(description="where: 'body', 'query', 'path' then the "
                                             "field names and list indices")
    msg: str = Field(description="what is wrong")
    type: str = Field(description="pydantic's error type, e.g. 'greater_than'")


class Problem(BaseModel):
    """RFC 9457 problem details: every 4xx and 5xx answer of this API."""

    type: str = Field("about:blank", description="a URI naming the kind of problem; "
                                                 "'about:blank': the status says it all")
    title: str = Field(description="the HTTP status's phrase, e.g. 'Not Found'")
    status: int = Field(description="the HTTP status code again", ge=400, le=599)
    detail: str = Field(description="what went wrong and where, for a person")
    instance: str | None = Field(None, description="the path of the request")
    errors: list[ValidationItem] | None = Field(
        None, description="request validation (422) only: each thing wrong, where")
    error_id: str | None = Field(None, description="500 only: the id of the traceback in "
                                                   "the server's log")


class ProblemResponse(JSONResponse):
    media_type = MEDIA_TYPE


def problem(status: int, detail: str, request: Request | None = None, headers=None,
            **extra) -> ProblemResponse:
    """The answer of an error: :class:`Problem` as ``application/problem+json``."""
    try:
        title = HTTPStatus(status).phrase
    except ValueError:
        title = f"HTTP {status}"
    body = {"type": "about:blank", "title": title, "status": status, "detail": detail,
            "instance": request.url.path if request is not None else None, **extra}
    return ProblemResponse(status_code=status, headers=headers,
                           content={k: v for k, v in body.items() if v is not None})


def responses(status: int, description: str) -> dict:
    """One entry of a route's ``responses=``: ``status`` answers a :class:`Problem`."""
    return {status: {"description": description, "model": Problem}}


def _validation_text(errors: list[dict]) -> str:
    parts = []
    for e in errors:
        loc = ".".join(str(p) for p in e["loc"])
        parts.append(f"{loc}: {e['msg']}" if loc else e["msg"])
    return "; ".join(parts) or "invalid request"


def allowed_methods(request: Request) -> str:
    """Every method the path takes (Starlette's 405 names only those of the first route
    on the path, and FastAPI makes a route per method)."""
    methods: set[str] = set()
    for route in request.app.router.routes:
        match, _ = route.matches(request.scope)
        if match != Match.NONE and getattr(route, "methods", None):
            methods |= route.methods
    return ", ".join(sorted(methods))


def install_problem_handlers(app: FastAPI) -> None:
    """HTTPException, request validation, InputError (422) and anything unexpected (500),
    all as :func:`problem`."""

    @app.exception_handler(InputError)
    async def input_error(request: Request, exc: InputError) -> ProblemResponse:
        return problem(422, str(exc), request)

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> ProblemResponse:
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        headers = getattr(exc, "headers", None)
        if exc.status_code == 405:
            headers = {**(headers or {}), "Allow": allowed_methods(request)}
        return problem(exc.status_code, detail, request, headers)

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request,
                               exc: RequestValidationError) -> ProblemResponse:
        # the input echoed back may be a whole upload: loc, msg and type say enough
        errors = [{"loc": [p if isinstance(p, int) else str(p) for p in e.get("loc", ())],
                   "msg": str(e.get("msg", "")), "type": str(e.get("type", ""))}
                  for e in exc.errors()]
        return problem(422, _validation_text(errors), request, errors=errors)

    @app.exception_handler(Exception)
    async def internal_error(request: Request, exc: Exception) -> ProblemResponse:
        error_id = secrets.token_hex(4)
        log.error("internal error %s on %s %s", error_id, request.method, request.url.path,
                  exc_info=exc)
        return problem(500, "internal error (logged)", request, error_id=error_id)


def document_problems(app: FastAPI) -> None:
    """The OpenAPI schema as the handlers answer: every 4xx and 5xx response is a
    :class:`Problem` in ``application/problem+json`` (FastAPI files a response model
    under the route's own media type, and documents its own ``HTTPValidationError``)."""
    build = app.openapi

    def openapi() -> dict[str, Any]:
        first = app.openapi_schema is None
        schema = build()  # FastAPI keeps it: patched once, in place
        if first:
            _problem_media_types(schema)
        return schema

    app.openapi = openapi


def _problem_media_types(schema: dict) -> None:
    ref = {"$ref": "#/components/schemas/Problem"}
    for operations in schema.get("paths", {}).values():
        for op in operations.values():
            for code, response in op.get("responses", {}).items():
                if code[0] not in "45":
                    continue
                response["content"] = {MEDIA_TYPE: {"schema": ref}}
    schemas = schema.get("components", {}).get("schemas", {})
    for name in ("HTTPValidationError", "ValidationError"):
        schemas.pop(name, None)
