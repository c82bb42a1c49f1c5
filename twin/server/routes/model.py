"""``/api/model``: modes and frequency responses of the linearized twin (eq. 5)."""

from __future__ import annotations

from typing import Literal

import numpy as np
from fastapi import APIRouter, HTTPException, Query

from twin.model.linear import OUTPUT_POINTS
from twin.server.models import Frf, Modes
from twin.server.routes.common import INVALID, SERVER_ERROR, StateDep
from twin.server.state import linear_model

router = APIRouter(prefix="/api/model", tags=["model"], responses=SERVER_ERROR)

Point = Literal[tuple(OUTPUT_POINTS)]  # type: ignore[valid-type]
AXES = ("ax", "ay", "az")


@router.get("/modes", summary="natural frequencies, damping ratios, mode shapes")
def modes(state: StateDep) -> Modes:
    """Of the 3-DOF twin linearized at its static equilibrium, for the set in force."""
    version = state.params.current
    lin = linear_model(version)
    return {"version": version.number, "coordinates": list(lin.coordinates),
            "modes": [{"f_hz": m.f_hz, "zeta": m.zeta, "f_damped_hz": m.f_damped_hz,
                       "shape": dict(zip(lin.coordinates, m.shape.tolist(), strict=True))}
                      for m in lin.modes()]}


@router.get("/frf", responses=INVALID, summary="frequency response from a force to a point")
def frf(input: Literal["f1", "f2"] = "f1", point: Point = "P0",
        f_lo_hz: float = Query(1.0, gt=0, le=1000), f_hi_hz: float = Query(30.0, gt=0, le=1000),
        n: int = Query(200, ge=2, le=5000), *, state: StateDep) -> Frf:
    """Complex response in (m/s^2)/N on a log-spaced grid, as magnitude and phase."""
    if f_hi_hz <= f_lo_hz:
        raise HTTPException(422, f"f_hi_hz = {f_hi_hz} must exceed f_lo_hz = {f_lo_hz}")
    version = state.params.current
    f_hz = np.geomspace(f_lo_hz, f_hi_hz, n)
    H = linear_model(version).frf(f_hz, input, point)
    return {"version": version.number, "input": input, "point": point,
            "description": OUTPUT_POINTS[point][1], "f_hz": f_hz.tolist(),
            "channels": {a: {"mag_mps2_per_N": np.abs(H[:, k]).tolist(),
                             "phase_deg": np.degrees(np.angle(H[:, k])).tolist()}
                         for k, a in enumerate(AXES)}}
