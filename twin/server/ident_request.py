"""The request of an identification run and the run settings, checked.

:func:`parse_request` turns a request body into a :class:`RunSpec` (what a run does),
naming the field that is wrong; a field left out takes its default from the ident
config's ``[plan]``. :func:`check_run_settings` checks the server config's
``[ident_runs]`` (:mod:`twin.server.ident_runs` explains each key); the values live in
``config/server.toml`` only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from twin.bus.keys import CarKeys
from twin.errors import InputError
from twin.tomlconfig import Integer, Kind, Number, key_mismatch, validate_sections

# the keys of [ident_runs] and their types; the values live in config/server.toml only
SETTINGS: dict[str, Kind] = {"lead_s": Number(), "min_lead_wall_s": Number("non_negative"),
                             "lead_gap_factor": Number("non_negative"), "max_lead_wall_s": Number(),
                             "command_batch_samples": Integer(), "data_timeout_s": Number(),
                             "stall_timeout_s": Number(), "deadline_factor": Number(),
                             "deadline_margin_s": Number(), "follow_window_s": Number(),
                             "follow_ratio": Number(),
                             "follow_min_fraction": Number("non_negative"),
                             "standstill_speed_m_s": Number(), "tail_s": Number("non_negative"),
                             "pre_s": Number("non_negative"), "abort_ramp_s": Number(),
                             "abort_margin_s": Number("non_negative"), "abort_timeout_s": Number(),
                             "abort_quiet_N": Number(), "max_gap_fraction": Number("non_negative"),
                             "max_steps": Integer(), "max_runs_kept": Integer(),
                             "follow_persist_s": Number("non_negative"), "align_search_s": Number(),
                             "disturbance_rtol": Number(), "max_replays": Integer(minimum=0),
                             "max_amplitude_N": Number()}
REQUEST_FIELDS = ("car", "actuator", "frequencies_hz", "plan", "amplitude_N", "source",
                  "recording")
PLAN_FIELDS = ("f_start_hz", "f_stop_hz", "f_step_hz")


def check_run_settings(table: dict, where: str) -> dict:
    """The [ident_runs] table checked: every key of :data:`SETTINGS` and no other, of its
    type, finite and > 0 (>= 0 where zero means none); errors name ``where`` and the key."""
    return validate_sections({"ident_runs": table}, {"ident_runs": SETTINGS},
                             where)["ident_runs"]


def run_settings(overrides: dict | None = None) -> dict:
    """The server config's [ident_runs] (``config/server.toml``) with ``overrides`` over
    it, checked as :func:`check_run_settings` checks the file."""
    from twin.server.config import load_config
    table = {**load_config()["ident_runs"], **(overrides or {})}
    return check_run_settings(table, "IdentRunManager cfg")


# ---- requests ----------------------------------------------------------------------------
@dataclass(frozen=True)
class RunSpec:
    """A checked request (:func:`parse_request`): what a run does."""

    source: str                          # "live" | "recording"
    car: str | None                      # "tower/car"
    actuators: tuple[int, ...]           # (1,), (2,) or (1, 2)
    actuator: str                        # as asked: "1" | "2" | "both"
    frequencies_hz: tuple[float, ...]    # live: the steps in order
    amplitude_N: float
    recording: str | None = None         # file name in recordings_dir
    recording_path: Path | None = None

    def to_dict(self) -> dict:
        return {"source": self.source, "car": self.car, "actuator": self.actuator,
                "frequencies_hz": list(self.frequencies_hz), "amplitude_N": self.amplitude_N,
                "recording": self.recording}


def _number(value, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) \
            or not math.isfinite(value):
        raise InputError(f"{name}: must be a finite number, got {value!r}")
    return float(value)


def parse_request(request, ident_cfg: dict, recordings_dir: Path | None, settings: dict,
                  live_ok: bool = True) -> RunSpec:
    """Check a request body; an :class:`InputError` names the field that is wrong. A
    field left out takes its default from the ident config's ``[plan]`` (``actuator``,
    ``amplitude_N``), as the API's request model states it."""
    if not isinstance(request, dict):
        raise InputError(f"request: must be a JSON object, got {type(request).__name__}")
    unknown = [k for k in request if k not in REQUEST_FIELDS]
    if unknown:
        raise InputError(f"{unknown[0]}: unknown field (known: {', '.join(REQUEST_FIELDS)})")
    source = request.get("source", "live")
    if source not in ("live", "recording"):
        raise InputError(f"source: 'live' or 'recording', got {source!r}")
    plan_cfg = ident_cfg["plan"]
    actuator = request.get("actuator", plan_cfg["actuator"])
    if isinstance(actuator, int) and not isinstance(actuator, bool):
        actuator = str(actuator)
    if actuator not in ("1", "2", "both"):
        raise InputError(f"actuator: '1', '2' or 'both', got {actuator!r}")
    actuators = (1, 2) if actuator == "both" else (int(actuator),)
    car = request.get("car")
    if car is not None or source == "live":
        if not isinstance(car, str) or car.count("/") != 1:
            raise InputError(f"car: 'tower/car' (e.g. 'rottweil/car1'), got {car!r}")
        try:
            CarKeys(*car.split("/"))
        except InputError as exc:
            raise InputError(f"car: {exc}") from None
    amplitude = request.get("amplitude_N", plan_cfg["amplitude_N"])
    amplitude = _number(amplitude, "amplitude_N")
    if amplitude <= 0:
        raise InputError(f"amplitude_N: must be > 0, got {amplitude!r}")
    if source == "live" and amplitude > settings["max_amplitude_N"]:
        raise InputError(f"amplitude_N: {amplitude:g} N is above the tower's force limit "
                         f"{settings['max_amplitude_N']:g} N")
    if source == "recording":
        for k in ("frequencies_hz", "plan"):
            if request.get(k) is not None:
                raise InputError(f"{k}: only for source 'live' (a recording brings its steps)")
        name = request.get("recording")
        if not isinstance(name, str) or not name.strip():
            raise InputError("recording: the name of a stored recording is needed for "
                             "source 'recording'")
        if recordings_dir is None:
            raise InputError("recording: this server keeps no recordings")
        if Path(name).name != name or name in (".", ".."):
            raise InputError(f"recording: a plain file name, got {name!r}")
        path = Path(recordings_dir) / name
        if not path.is_file():
            raise InputError(f"recording: no recording {name!r}")
        return RunSpec("recording", car, actuators, actuator, (), amplitude, name, path)
    if request.get("recording") is not None:
        raise InputError("recording: only for source 'recording'")
    if not live_ok:
        raise InputError("source: 'live' needs the bus, and this server runs without a "
                         "bus session (use source 'recording')")
    freqs = _frequencies(request, plan_cfg, settings)
    return RunSpec("live", car, actuators, actuator, freqs, amplitude)


def _frequencies(request: dict, plan_cfg: dict, settings: dict) -> tuple[float, ...]:
    given, plan = request.get("frequencies_hz"), request.get("plan")
    if given is not None and plan is not None:
        raise InputError("frequencies_hz: give frequencies_hz or plan, not both")
    f_max = plan_cfg["fs_hz"] / 4
    if given is not None:
        if not isinstance(given, list) or not given:
            raise InputError(f"frequencies_hz: a non-empty list of frequencies in Hz, "
                             f"got {given!r}")
        freqs = [_number(f, f"frequencies_hz[{k}]") for k, f in enumerate(given)]
        name = "frequencies_hz"
    else:
        if plan is None:
            plan = {k: plan_cfg[k] for k in PLAN_FIELDS}
        if not isinstance(plan, dict):
            raise InputError(f"plan: an object with {', '.join(PLAN_FIELDS)}, got {plan!r}")
        unknown, missing = key_mismatch(plan, PLAN_FIELDS)
        if unknown is not None:
            raise InputError(f"plan.{unknown}: unknown field (known: "
                             f"{', '.join(PLAN_FIELDS)})")
        if missing is not None:
            raise InputError(f"plan.{missing}: missing")
        f0, f1, df = (_number(plan[k], f"plan.{k}") for k in PLAN_FIELDS)
        if df <= 0:
            raise InputError(f"plan.f_step_hz: must be > 0, got {df!r}")
        if f1 < f0:
            raise InputError(f"plan.f_stop_hz: {f1} is below plan.f_start_hz {f0}")
        n = int(math.floor((f1 - f0) / df + 1e-9)) + 1
        if n > settings["max_steps"]:
            raise InputError(f"plan: {n} steps, at most {settings['max_steps']}")
        freqs = [f0 + df * k for k in range(n)]
        name = "plan"
    if len(freqs) > settings["max_steps"]:
        raise InputError(f"{name}: {len(freqs)} steps, at most {settings['max_steps']}")
    for k, f in enumerate(freqs):
        if not 0 < f < f_max:
            where = f"frequencies_hz[{k}]" if name == "frequencies_hz" else "plan"
            raise InputError(f"{where}: {f} Hz must lie in (0, {f_max}) Hz (below fs/4 of "
                             "the plan)")
    if len(set(freqs)) != len(freqs):
        raise InputError(f"{name}: a frequency appears twice")
    return tuple(float(f) for f in freqs)


# ---- runs --------------------------------------------------------------------------------
