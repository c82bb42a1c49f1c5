"""What every route module needs: the server state, the token check and the error
responses routes declare."""

from __future__ import annotations

import secrets
from typing import Annotated

from fastapi import Depends, HTTPException, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from twin.server.problem import responses
from twin.server.state import ServerState

_bearer = HTTPBearer(auto_error=False, description="the token `twin serve` printed at start")


# every error answers a twin.server.problem.Problem (application/problem+json)
UNAUTHORIZED = responses(401, "missing or wrong bearer token")
INVALID = responses(422, "invalid input; `detail` says what and where (`errors`: each "
                         "item, for request validation)")
NOT_FOUND = responses(404, "no such item")
CONFLICT = responses(409, "the request does not fit the current state")
BUSY = responses(409, "a diagnosis is already running; `detail` says which")
TOO_LARGE = responses(413, "upload larger than [http] max_upload_bytes")
BAD_BODY = responses(400, "a body that cannot be parsed (broken JSON or multipart)")
UNSUPPORTED = responses(415, "a body of another media type than the route takes")
SERVER_ERROR = responses(500, "an error nobody expected: logged under `error_id`, "
                              "nothing of it in the answer")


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
StateDep = Annotated[ServerState, Depends(get_state)]  # a route's typed state parameter


def not_found(what: str, name) -> HTTPException:
    return HTTPException(404, f"no {what} {name!r}")
