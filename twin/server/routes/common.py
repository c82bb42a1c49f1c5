"""What every route module needs: the server state and the token check."""

from __future__ import annotations

import secrets
from typing import Annotated, Any

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer
from pydantic import BaseModel, Field

from twin.server.state import ServerState

_bearer = HTTPBearer(auto_error=False, description="the token `twin serve` printed at start")



class ErrorBody(BaseModel):
    """Every error answer of the API (twin.server.app: one shape for all)."""

    detail: str = Field(description="what went wrong and where, for a person")
    status: int = Field(description="the HTTP status again")
    errors: list[dict[str, Any]] | None = Field(
        None, description="request validation only: each {loc, msg, type}")
    error_id: str | None = Field(None, description="500 only: the traceback's id in the "
                                                   "server log")


UNAUTHORIZED = {401: {"description": "missing or wrong bearer token", "model": ErrorBody}}
INVALID = {422: {"description": "invalid input; `detail` says what and where",
                 "model": ErrorBody}}
NOT_FOUND = {404: {"description": "no such item", "model": ErrorBody}}
CONFLICT = {409: {"description": "the request does not fit the current state",
                  "model": ErrorBody}}


def get_state(request: Request) -> ServerState:
    return request.app.state.twin


def require_token(request: Request, credentials: Annotated[
        HTTPAuthorizationCredentials | None, Depends(_bearer)]) -> None:
    """Mutating endpoints: ``Authorization: Bearer <token>`` or 401."""
    token = get_state(request).token
    given = credentials.credentials if credentials else ""
    if not secrets.compare_digest(given.encode(), token.encode()):
        raise HTTPException(401, "missing or wrong token: send 'Authorization: Bearer "
                                 "<token>' (printed by twin serve at start)",
                            headers={"WWW-Authenticate": "Bearer"})


Authorized = Depends(require_token)
State = Depends(get_state)


def not_found(what: str, name) -> HTTPException:
    return HTTPException(404, f"no {what} {name!r}")
