"""The success responses of the REST API, one pydantic model per answer (SI units, each
field naming its unit).

Small answers are modelled whole (:class:`Closed`). Large results whose inside belongs to
the analysis that made them (a comfort report, a gap diagnosis, an identification result)
have their stable top-level fields modelled and the rest allowed explicitly
(:class:`Open`).
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field


class Closed(BaseModel):
    """An answer modelled whole: a field the route returns and the model lacks is an error
    (500, in the tests), not a field silently dropped."""

    model_config = ConfigDict(extra="forbid")


class Open(BaseModel):
    """A result with more fields than those modelled: they are passed on as they are."""

    model_config = ConfigDict(extra="allow")


# ---- live --------------------------------------------------------------------------------
class Health(Closed):
    status: Literal["ok", "degraded"] = Field(description="ok only when every part is up")
    reasons: list[str] = Field(description="each part that is down, for a person")
    cars_failed: list[str] = Field(description="tower/car of each car whose twin failed")
    version: str = Field(description="the multi-twin package's version")
    uptime_s: float = Field(description="since the server started (s)")
    viser_url: str | None = Field(description="the 3D view, or null without one")
    bus: bool = Field(description="whether the server has a zenoh session")
    emulator: str | None = Field(description="the embedded emulator's state, null: none")
    emulator_restarts: int | None = Field(description="restarts of the embedded emulator")
    emulator_last_exit_code: int | None
    cars: int = Field(description="cars the server buffers data of")


class CarEntry(Closed):
    car: str = Field(description="tower/car")
    status: str = Field(description="running, or failed (see reason)")
    reason: str | None = Field(description="why the twin of the car failed")
    health: dict[str, Any] = Field(description="the car's health as `twin live` publishes "
                                               "it: latencies (s), lag (s), drops, ...")
    stale_s: float = Field(description="since the car's newest data arrived (s)")
    samples_buffered: int = Field(description="samples the server keeps of the car")
    fs_hz: float | None = Field(description="the car's sampling rate (Hz)")
    worker: str | None = Field(None, description="the twin worker that follows the car "
                                                "(null: the server's twin, not a worker)")
    params_version: int | None = Field(None, description="the parameter version the car's "
                                       "twin runs (/api/params/versions), as its health "
                                       "says; null: unknown or a worker's own file")
    followed_here: bool = Field(True, description="true: this server's twin follows the car; "
                                                  "false: another worker does, and the server "
                                                  "keeps its outputs from the bus (no inputs, "
                                                  "no pose: no live gap diagnosis, no 3D view)")


class Scene(Closed):
    viser_url: str | None = Field(description="the 3D view, or null without one")
    car: str | None = Field(description="tower/car shown")
    deflection_scale: float = Field(description="drawn deflection / true deflection")
    mode: Literal["live", "playback"] | None = Field(description="null without a 3D view")
    recording: str | None = Field(description="the recording played back")


# ---- parameters ----------------------------------------------------------------------------
class ParamValue(Closed):
    key: str = Field(description="section.name_unit, e.g. bearing.c_Nm_per_rad")
    value: Any = Field(description="a number or a list of numbers, in the key's unit")
    unit: str
    source: str = Field(description="whether Table 1 gives it or it is a choice")
    description: str


class ParamVersion(Closed):
    version: int
    created_utc: str = Field(description="ISO 8601, UTC")
    note: str = Field(description="why the set changed")
    changed: list[str] = Field(description="the keys this version changed")
    source: str = Field(description="where the set came from")
    values: list[ParamValue]


class VersionSummary(Closed):
    version: int
    created_utc: str = Field(description="ISO 8601, UTC")
    note: str
    changed: list[str]
    active: bool = Field(description="the version in force")


class Adopted(ParamVersion):
    forced: bool = Field(description="adopted although its diagnostics called it unusable")
    run: str = Field(description="the identification run the values came from")


# ---- model ---------------------------------------------------------------------------------
class Mode(Closed):
    f_hz: float = Field(description="undamped natural frequency (Hz)")
    zeta: float = Field(description="damping ratio (1)")
    f_damped_hz: float = Field(description="damped natural frequency (Hz)")
    shape: dict[str, float] = Field(description="the mode shape by coordinate")


class Modes(Closed):
    version: int = Field(description="the parameter version")
    coordinates: list[str]
    modes: list[Mode]


class FrfChannel(Closed):
    mag_mps2_per_N: list[float] = Field(description="|H| ((m/s^2)/N) at each f_hz")
    phase_deg: list[float] = Field(description="arg H (degrees) at each f_hz")


class Frf(Closed):
    version: int = Field(description="the parameter version")
    input: Literal["f1", "f2"] = Field(description="the actuator force (N)")
    point: str = Field(description="the output point")
    description: str = Field(description="where the point is")
    f_hz: list[float] = Field(description="the frequency grid (Hz)")
    channels: dict[str, FrfChannel] = Field(description="by axis ax, ay, az")


# ---- identification ------------------------------------------------------------------------
class RunProgress(Open):
    step: int = Field(description="steps done")
    of: int = Field(description="steps in all")
    f_hz: float | None = Field(description="the step's frequency (Hz)")


class RunAsked(Closed):
    source: Literal["live", "recording"]
    car: str | None
    actuator: Literal["1", "2", "both"]
    frequencies_hz: list[float] = Field(description="the steps (Hz); a recording: none")
    amplitude_N: float = Field(description="force amplitude of every step (N)")
    recording: str | None


class IdentResult(Open):
    """A run's result: in full its measured ``responses``, the ``fit`` and the ``fitted``
    curves, ``adoptable_values`` and ``unusable_reasons``; in the list of runs only the
    fitted ``params`` and ``modes``."""

    adopt_url: str | None = Field(description="POST it to adopt the fit; null: the fit "
                                              "failed")
    usable: bool | None = Field(None, description="whether the fit's own diagnostics "
                                                  "call it usable")


class Run(Closed):
    """An identification run; ``result`` once it is done (its fit, diagnostics and the
    measured frequency response; in the list only the fitted values)."""

    id: str
    car: str | None = Field(description="tower/car")
    source: Literal["live", "recording"]
    actuator: Literal["1", "2", "both"]
    status: str = Field(description="queued, running, fitting, done, failed or aborted")
    progress: RunProgress
    created_utc: str
    started_utc: str | None
    finished_utc: str | None
    error: str | None = Field(description="why the run failed")
    request: RunAsked
    info: dict[str, Any] = Field(description="what the run noted on its way")
    warnings: list[Any]
    result: IdentResult | None


# ---- comfort -------------------------------------------------------------------------------
class ComfortReport(Open):
    """The ``twin comfort --json`` object (per axis x, y, z: ISO 18738-1 peak-to-peak and
    A95 values, VDI 2057 weighted RMS, m/s^2), with the VDI 2057 band limits used."""

    source: str = Field(description="what was rated")
    format: str = Field(description="the input's format")
    fs_hz: float = Field(description="sampling rate (Hz)")
    duration_s: float = Field(description="length rated (s)")
    resampled: bool
    motion_note: str
    units: dict[str, str]
    vdi2057: dict[str, Any] = Field(description="the band limits rated by")


# ---- recordings ----------------------------------------------------------------------------
class RecordingInfo(Open):
    name: str
    size_bytes: int
    created_utc: str = Field(description="the file's time, ISO 8601 UTC")
    format: str = Field(description="mcap, csv, evimp1 or unknown")
    duration_s: float | None = Field(description="length (s), when known")


class RecorderStatus(Closed):
    active: bool
    name: str | None = None
    messages: int | None = Field(None, description="messages written so far")
    elapsed_s: float | None = Field(None, description="since the recorder started (s)")


class RecordingDone(Closed):
    name: str
    active: Literal[False]
    duration_s: float = Field(description="wall time recorded (s)")
    messages: dict[str, int] = Field(description="messages by key")
    total_messages: int
    dropped: dict[str, Any] = Field(description="samples the recorder dropped, by reason")
    size_bytes: int


# ---- gap -----------------------------------------------------------------------------------
class GapServer(Open):
    params_version: int = Field(description="the parameter version diagnosed against")
    request: dict[str, Any] = Field(description="the request as given")
    finished_utc: str


class GapResult(Open):
    """The ``multi-twin.gap.v1`` object of ``Diagnosis.to_dict()`` (gap map, ranking,
    gap before and after, decimated signals, ...), plus ``server``."""

    schema_: str = Field(alias="schema", description="multi-twin.gap.v1")
    source: str
    car: str | None
    duration_s: float = Field(description="length diagnosed (s)")
    fs_hz: float = Field(description="sampling rate (Hz)")
    verdict: str
    found: list[str] = Field(description="the effects that explain the gap")
    description: str
    server: GapServer


class GapLast(Closed):
    source: str | None
    verdict: str | None
    finished_utc: str


class GapStatus(Closed):
    running: bool
    last: GapLast | None = Field(None, description="not running: the last result's summary")
    request: dict[str, Any] | None = Field(None, description="running: what runs")
    started_utc: str | None = None
    elapsed_s: float | None = Field(None, description="running: for how long (s)")
