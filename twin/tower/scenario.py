"""Emulator scenarios: which car, what the sensors and the bridge do, rides, effects.

A scenario file (``config/scenarios/*.toml``) may name a ``base`` scenario whose values
it overrides. Every key is checked against :data:`SCHEMA`; an unknown or ill-typed key
gets an :class:`~twin.errors.InputError` naming the file and the key.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from twin.errors import InputError
from twin.params import config_dir
from twin.tomlconfig import (
    Choice,
    Integer,
    Kind,
    ListOf,
    Number,
    PerAxis,
    Text,
    Vector,
    read_toml,
    section_table,
)

SCENARIO_SCHEMA = "multi-twin.scenario.v1"
# [bridge] layout: a block as five batches (one per sensor stream), or as one car frame
LAYOUTS = ("streams", "frames")

PLANT_MODELS = ("native", "mujoco")
DELAY_STREAMS = ("cabin", "sledge", "actuator")

# the kinds of twin.tomlconfig: > 0 unless said otherwise
POS, NONNEG, SIGNED = Number(), Number("non_negative"), Number("any")
VEC3 = Vector(3)
ACTUATOR = Integer(choices=(1, 2))
TRIPS = ListOf()      # [start_s, distance_m, v_max, a_max, j_max] each (_check_semantics)
PROGRAM = ListOf()    # [actuator, amplitude_N] each (_check_semantics)
SCHEMA: dict[str, dict[str, Kind]] = {
    "car": {"tower": Text(), "car": Text()},
    "plant": {"drive": Choice(("pi", "ideal")), "model": Choice(PLANT_MODELS),
              "structural_mode_mass_kg": POS},
    "sensors": {"fs_hz": POS, "batch_samples": Integer(minimum=1),
                "accel_noise_m_s2": NONNEG, "gyro_noise_rad_s": NONNEG,
                "accel_bias_m_s2": VEC3, "gyro_bias_rad_s": VEC3, "accel_lsb_m_s2": NONNEG,
                "gyro_lsb_rad_s": NONNEG, "force_noise_N": NONNEG, "clock_offset_s": SIGNED,
                "clock_drift_ppm": SIGNED},
    "bridge": {"jitter_ms": NONNEG, "dropout_probability": NONNEG,
               "layout": Choice(LAYOUTS)},
    "rail": {"roughness_m": NONNEG, "correlation_length_m": POS, "shaft_length_m": POS},
    "ride": {"trips": TRIPS, "period_s": POS},
    "excitation": {"actuator": ACTUATOR, "amplitude_N": NONNEG,
                   "frequencies_hz": ListOf(POS), "step_s": POS, "start_s": NONNEG,
                   "stop_s": Number(finite=False), "program": PROGRAM},
    "safety": {"force_limit_N": POS, "frequency_limit_hz": POS, "watchdog_s": POS,
               "ramp_s": POS, "standstill_speed_m_s": POS},
}
EFFECTS: dict[str, dict[str, Kind]] = {
    "structural_mode": {"f_hz": POS, "zeta": NONNEG, "gain": SIGNED, "direction": VEC3},
    "sensor_misalignment": {"rpy_rad": VEC3},
    "delay": {"stream": Choice(DELAY_STREAMS), "delay_s": NONNEG},
    "force_ripple": {"amplitude": NONNEG, "period_m": POS, "phase_rad": NONNEG},
    "actuator_lag": {"bandwidth_hz": POS},
    # bearing torque -c q (1 + cubic_ratio (q / reference_rad)^2) per Cardan axis:
    # cubic_ratio > 0 hardens, < 0 softens (twin.model.multibody)
    "stiffness_nonlinearity": {"cubic_ratio": PerAxis(SIGNED), "reference_rad": POS},
    # Coulomb friction at the bearing, -torque_Nm tanh(q' / smoothing_rad_s) per axis
    "friction": {"torque_Nm": PerAxis(NONNEG), "smoothing_rad_s": POS},
    # out of the gap diagnosis's library, MuJoCo plant only (twin.tower.mujoco_model):
    # actuator i's mount on the frame elastic along x, a mode of f_hz and zeta on the
    # actuator's masses
    "mount_compliance": {"actuator": ACTUATOR, "f_hz": POS, "zeta": NONNEG},
    # ... and with play: soft_ratio times that stiffness within +-gap_m, the full outside
    "joint_play": {"actuator": ACTUATOR, "gap_m": POS, "f_hz": POS, "zeta": NONNEG,
                   "soft_ratio": POS},
}
# effects only the MuJoCo plant has (the native plant refuses them)
MUJOCO_ONLY = ("mount_compliance", "joint_play")
# keys an effect may leave out (the default is named in the comment)
EFFECTS_OPTIONAL: dict[str, dict[str, Kind]] = {
    # the modal mass of the MuJoCo plant's structural mode (default plant.structural_mode_
    # mass_kg); the native plant's mode is a filter on the reading and has no mass
    "structural_mode": {"mass_kg": POS},
}


@dataclass
class Scenario:
    """A validated scenario: ``values[section][key]``, ``effects[name][key]``."""

    name: str
    seed: int
    values: dict[str, dict[str, Any]]
    effects: dict[str, dict[str, Any]]
    source: str

    def __getitem__(self, section: str) -> dict[str, Any]:
        return self.values[section]

    def with_effects(self, effects: dict[str, dict[str, Any]], seed: int | None = None
                     ) -> Scenario:
        """A copy with other effects (validated), for generated experiments."""
        raw = {"schema": SCENARIO_SCHEMA, "name": self.name,
               "seed": self.seed if seed is None else seed,
               **copy.deepcopy(self.values), "effects": copy.deepcopy(effects)}
        return _validate(raw, self.source)


def default_scenario_path() -> Path:
    return config_dir() / "scenarios" / "demo.toml"


def _merge(base: dict, over: dict) -> dict:
    out = copy.deepcopy(base)
    for key, value in over.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def scenario_path(name_or_path: str | Path | None) -> Path:
    """A scenario file: a path, or the name of one in ``config/scenarios`` ("demo")."""
    if name_or_path is None:
        return default_scenario_path()
    path = Path(name_or_path)
    named = default_scenario_path().parent / f"{name_or_path}.toml"
    if not path.exists() and path.suffix == "" and named.exists():
        return named
    return path


def load_scenario(path: str | Path | None = None) -> Scenario:
    """A scenario by path or by name (see :func:`scenario_path`), its bases merged."""
    path = scenario_path(path)
    raw = read_toml(path)
    seen = {path.resolve()}
    here = path  # a base is named relative to the file that names it
    while "base" in raw:
        base_path = here.parent / raw.pop("base")
        if base_path.resolve() in seen:
            raise InputError(f"{here}: key 'base': scenarios include each other")
        seen.add(base_path.resolve())
        raw = _merge(read_toml(base_path), raw)
        here = base_path
    return _validate(raw, str(path))


def _validate(raw: dict, where: str) -> Scenario:
    if raw.get("schema") != SCENARIO_SCHEMA:
        raise InputError(f"{where}: key 'schema': expected {SCENARIO_SCHEMA!r}, "
                         f"got {raw.get('schema')!r}")
    values: dict[str, dict[str, Any]] = {}
    for section, keys in SCHEMA.items():
        sec = section_table(raw, section, keys, where)
        values[section] = {k: kind.check(sec[k], f"{where}: key '{section}.{k}'")
                           for k, kind in keys.items()}
    effects: dict[str, dict[str, Any]] = {}
    for name, eff in (raw.get("effects") or {}).items():
        if name not in EFFECTS:
            raise InputError(f"{where}: unknown effect 'effects.{name}' "
                             f"(known: {', '.join(EFFECTS)})")
        keys = dict(EFFECTS[name])
        if isinstance(eff, dict):
            keys.update({k: kind for k, kind in EFFECTS_OPTIONAL.get(name, {}).items()
                         if k in eff})
        section_table(raw, f"effects.{name}", keys, where)
        effects[name] = {k: kind.check(eff[k], f"{where}: key 'effects.{name}.{k}'")
                         for k, kind in keys.items()}
    for key in raw:
        if key not in (*SCHEMA, "effects", "schema", "name", "seed"):
            raise InputError(f"{where}: unknown key '{key}'")
    _check_semantics(values, effects, where)
    return Scenario(str(raw.get("name", where)), int(raw.get("seed", 0)), values, effects,
                    where)


def _check_semantics(v: dict, effects: dict, where: str) -> None:
    if v["bridge"]["dropout_probability"] >= 1:
        raise InputError(f"{where}: key 'bridge.dropout_probability': must be < 1")
    for k, trip in enumerate(v["ride"]["trips"]):
        if (not isinstance(trip, list) or len(trip) != 5
                or not all(isinstance(x, (int, float)) for x in trip)
                or min(trip[2:]) <= 0 or trip[1] == 0):
            raise InputError(f"{where}: key 'ride.trips': trip {k + 1} must be "
                             "[start_s, distance_m (!= 0), v_max, a_max, j_max (> 0)]")
    for k, block in enumerate(v["excitation"]["program"]):
        if (not isinstance(block, list) or len(block) != 2 or block[0] not in (1, 2)
                or not isinstance(block[1], (int, float)) or block[1] < 0):
            raise InputError(f"{where}: key 'excitation.program': block {k + 1} must be "
                             "[actuator (1 or 2), amplitude_N (>= 0)]")
    _check_mount(v, effects, where)


def _check_mount(v: dict, effects: dict, where: str) -> None:
    """The out-of-library mount effects: MuJoCo plant only, one of them, actuator 1 or 2."""
    mount = [name for name in MUJOCO_ONLY if name in effects]
    if mount and v["plant"]["model"] != "mujoco":
        raise InputError(f"{where}: effect 'effects.{mount[0]}' needs plant.model = "
                         f"'mujoco' (the native plant has no such physics; got "
                         f"{v['plant']['model']!r})")
    if len(mount) > 1:
        raise InputError(f"{where}: effects 'effects.{mount[0]}' and 'effects.{mount[1]}' "
                         "act on the same actuator mount: one only")
    if "joint_play" in effects and effects["joint_play"]["soft_ratio"] >= 1:
        raise InputError(f"{where}: key 'effects.joint_play.soft_ratio': must be < 1 "
                         "(the spring within the play is the softer)")
