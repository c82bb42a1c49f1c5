"""``/api/ident/runs``: stepped-sine identification runs and adopting their result."""

from typing import Annotated, Literal

from fastapi import APIRouter, HTTPException
from pydantic import BaseModel, ConfigDict, Field

from twin.server.models import Adopted, Run
from twin.server.request_limits import RequestLimits
from twin.server.routes.common import (
    BAD_BODY,
    CONFLICT,
    INVALID,
    NOT_FOUND,
    SERVER_ERROR,
    UNAUTHORIZED,
    Authorized,
    StateDep,
    not_found,
)

PREFIX, TAGS = "/api/ident/runs", ["identification"]
router = APIRouter(prefix=PREFIX, tags=TAGS, responses=SERVER_ERROR)


def run_request(limits: RequestLimits) -> type[BaseModel]:
    """The body of ``POST /api/ident/runs``, bounded as :mod:`twin.server.ident_runs`
    checks it (the tower's force limit, the steps a run may have, fs/4 of the plan)."""
    below = limits.frequency_below_hz
    step_hz = Annotated[float, Field(gt=0, lt=below)]

    class PlanRange(BaseModel):
        f_start_hz: float = Field(gt=0, lt=below, description="first step (Hz)")
        f_stop_hz: float = Field(gt=0, lt=below, description="last step at most (Hz)")
        f_step_hz: float = Field(gt=0, description="between steps (Hz)")

    class RunRequest(BaseModel):
        """A stepped sine on the actuator(s) of a car, or the analysis of a recording."""

        car: str = Field("rottweil/car1", description="tower/car")
        actuator: Literal["1", "2", "both"] = Field(
            limits.actuator_default, description="the actuator(s) excited, in turn for "
                                                 "both (default: ident config plan.actuator)")
        frequencies_hz: list[step_hz] | None = Field(
            None, min_length=1, max_length=limits.steps_max,
            description=f"the steps (Hz), each below {below:g} Hz (fs/4 of the plan), at "
                        f"most [ident_runs] max_steps (or give plan)")
        plan: PlanRange | None = None
        amplitude_N: float = Field(limits.amplitude_default_N, gt=0,
                                   le=limits.amplitude_max_N,
                                   description="force amplitude (N), at most the tower's "
                                               "force limit ([ident_runs] max_amplitude_N); "
                                               "default: ident config plan.amplitude_N")
        source: Literal["live", "recording"] = "live"
        recording: str | None = Field(None, max_length=limits.name_chars,
                                      description="stored recording (source recording)")

    return RunRequest


def manager(state):
    if state.ident is None:
        raise HTTPException(409, "identification runs need the bus: the server has none")
    return state.ident


def _run(state, run_id: str) -> dict:
    try:
        return manager(state).get(run_id)
    except KeyError:
        raise HTTPException(404, f"no identification run {run_id!r}") from None


def check_live_car(state, car: str) -> None:
    """404 for a well-formed ``tower/car`` the twin has not seen on the bus (a malformed
    one is left to the run's own check, which answers 422 saying the form)."""
    from twin.bus.keys import CarKeys
    from twin.errors import InputError
    if not isinstance(car, str) or car.count("/") != 1:
        return
    try:
        CarKeys(*car.split("/"))
    except InputError:
        return
    try:
        state.hub.car(car)
    except KeyError:
        raise not_found("car", car) from None


def configured_router(limits: RequestLimits) -> APIRouter:
    """The routes whose request bounds come from the config in force."""
    out = APIRouter(prefix=PREFIX, tags=TAGS, responses=SERVER_ERROR)
    RunRequest = run_request(limits)

    @out.post("", status_code=202, dependencies=[Authorized],
              responses=BAD_BODY | UNAUTHORIZED | NOT_FOUND | INVALID | CONFLICT,
              summary="start a run")
    def start_run(request: RunRequest, state: StateDep) -> Run:
        """Returns at once with the run's id; poll ``GET /api/ident/runs/{id}``. A live
        run commands the actuators over the bus, within the tower's safety limits; a car
        the twin does not follow is 404."""
        return start(state, request)

    return out


def start(state, request) -> dict:
    from twin.server.ident_runs import RunConflict
    from twin.server.recordings import check_name
    if request.recording is not None:
        check_name(request.recording, state.recordings.limits)
    if request.source == "live" and state.ident is not None:
        check_live_car(state, request.car)
    body = request.model_dump(exclude_none=True)
    if request.plan is not None:
        body["plan"] = request.plan.model_dump()
    try:
        return manager(state).start(body)
    except RunConflict as exc:
        raise HTTPException(409, str(exc)) from None


@router.get("", summary="every run, without the measured data")
def list_runs(state: StateDep) -> list[Run]:
    return [] if state.ident is None else state.ident.list()


@router.get("/{run_id}", responses=NOT_FOUND | CONFLICT,
            summary="status, progress and result")
def get_run(run_id: str, state: StateDep) -> Run:
    return _run(state, run_id)


@router.delete("/{run_id}", dependencies=[Authorized],
               responses=UNAUTHORIZED | NOT_FOUND | CONFLICT,
               summary="abort a run: the actuators ramp to zero")
def abort_run(run_id: str, state: StateDep) -> Run:
    _run(state, run_id)
    return manager(state).abort(run_id)


class AdoptRequest(BaseModel):
    """Optional body of the adopt request; no body: not forced."""

    model_config = ConfigDict(extra="forbid")  # a misspelt "force" must not pass unforced
    force: bool = Field(False, description="adopt a fit its own diagnostics call unusable "
                                           "(the run's unusable_reasons); recorded as forced")


@router.post("/{run_id}/adopt", status_code=201, dependencies=[Authorized],
             responses=BAD_BODY | UNAUTHORIZED | NOT_FOUND | CONFLICT | INVALID,
             summary="the fitted values as a new parameter version")
def adopt_run(run_id: str, state: StateDep, request: AdoptRequest | None = None) -> Adopted:
    """409 when the run is not done, or when its fit is unusable (the reasons in
    ``detail``; the run's ``result.unusable_reasons``) and ``force`` is not set."""
    from twin.server.ident_adopt import AdoptRefused, adopt
    from twin.server.ident_runs import RunConflict
    _run(state, run_id)
    try:
        return adopt(manager(state), state.params, run_id,
                     force=request is not None and request.force)
    except (RunConflict, AdoptRefused) as exc:
        raise HTTPException(409, str(exc)) from None
