"""``/api/params``: the parameter set in force, edits, versions."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, Field

from twin.server.models import ParamVersion, VersionSummary
from twin.server.routes.common import (
    BAD_BODY,
    INVALID,
    NOT_FOUND,
    SERVER_ERROR,
    UNAUTHORIZED,
    Authorized,
    StateDep,
)

router = APIRouter(prefix="/api/params", tags=["parameters"], responses=SERVER_ERROR)


class ParamsUpdate(BaseModel):
    """Keys of ``GET /api/params`` with new values (SI, the unit each key names)."""

    values: dict[str, Any] = Field(examples=[{"bearing.c_Nm_per_rad": [4.2e5, 4.1e5, 4.0e5]}])
    note: str = Field("", max_length=500, description="why the set changed")


@router.get("", summary="the parameter set in force")
def get_params(state: StateDep) -> ParamVersion:
    """Every key with value, unit and whether Table 1 gives it or it is a choice."""
    return state.params.current.to_dict()


@router.put("", status_code=201, dependencies=[Authorized],
            responses=BAD_BODY | UNAUTHORIZED | INVALID,
            summary="change parameters: a new version")
def put_params(update: ParamsUpdate, state: StateDep) -> ParamVersion:
    """Validated as a whole; a refused set (422, with the reason) leaves the old one in
    force. The live twin restarts from the new set."""
    return state.params.update(update.values, update.note).to_dict()


@router.get("/versions", summary="every version, the one in force marked active")
def list_versions(state: StateDep) -> list[VersionSummary]:
    return state.params.list()


@router.get("/versions/{version}", responses=NOT_FOUND | INVALID, summary="one version")
def get_version(version: int, state: StateDep) -> ParamVersion:
    try:
        return state.params.get(version).to_dict()
    except KeyError:
        raise HTTPException(404, f"no parameter version {version}") from None


@router.post("/versions/{version}/activate", dependencies=[Authorized],
             responses=UNAUTHORIZED | NOT_FOUND | INVALID,
             summary="put an earlier version in force")
def activate_version(version: int, state: StateDep) -> ParamVersion:
    """422 when the version is not admissible by today's checks (the set in force stays)."""
    try:
        return state.params.activate(version).to_dict()
    except KeyError:
        raise HTTPException(404, f"no parameter version {version}") from None
