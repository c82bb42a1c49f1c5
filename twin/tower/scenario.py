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
from twin.tomlconfig import read_toml, section_table

SCENARIO_SCHEMA = "multi-twin.scenario.v1"

# section -> key -> (type, check)
NUM, INT, STR, VEC3, LIST = "num", "int", "str", "vec3", "list"
AXES = "axes"  # per bearing axis (alpha_b, beta_b, gamma_b): one number for all, or three
SCHEMA: dict[str, dict[str, str]] = {
    "car": {"tower": STR, "car": STR},
    "plant": {"drive": STR, "model": STR, "structural_mode_mass_kg": NUM},
    "sensors": {"fs_hz": NUM, "batch_samples": INT, "accel_noise_m_s2": NUM,
                "gyro_noise_rad_s": NUM, "accel_bias_m_s2": VEC3, "gyro_bias_rad_s": VEC3,
                "accel_lsb_m_s2": NUM, "gyro_lsb_rad_s": NUM, "force_noise_N": NUM,
                "clock_offset_s": NUM, "clock_drift_ppm": NUM},
    "bridge": {"jitter_ms": NUM, "dropout_probability": NUM},
    "rail": {"roughness_m": NUM, "correlation_length_m": NUM, "shaft_length_m": NUM},
    "ride": {"trips": LIST, "period_s": NUM},
    "excitation": {"actuator": INT, "amplitude_N": NUM, "frequencies_hz": LIST,
                   "step_s": NUM, "start_s": NUM, "stop_s": NUM, "program": LIST},
    "safety": {"force_limit_N": NUM, "frequency_limit_hz": NUM, "watchdog_s": NUM,
               "ramp_s": NUM, "standstill_speed_m_s": NUM},
}
EFFECTS: dict[str, dict[str, str]] = {
    "structural_mode": {"f_hz": NUM, "zeta": NUM, "gain": NUM, "direction": VEC3},
    "sensor_misalignment": {"rpy_rad": VEC3},
    "delay": {"stream": STR, "delay_s": NUM},
    "force_ripple": {"amplitude": NUM, "period_m": NUM, "phase_rad": NUM},
    "actuator_lag": {"bandwidth_hz": NUM},
    # bearing torque -c q (1 + cubic_ratio (q / reference_rad)^2) per Cardan axis:
    # cubic_ratio > 0 hardens, < 0 softens (twin.model.multibody)
    "stiffness_nonlinearity": {"cubic_ratio": AXES, "reference_rad": NUM},
    # Coulomb friction at the bearing, -torque_Nm tanh(q' / smoothing_rad_s) per axis
    "friction": {"torque_Nm": AXES, "smoothing_rad_s": NUM},
    # out of the gap diagnosis's library, MuJoCo plant only (twin.tower.mujoco_model):
    # actuator i's mount on the frame elastic along x, a mode of f_hz and zeta on the
    # actuator's masses
    "mount_compliance": {"actuator": INT, "f_hz": NUM, "zeta": NUM},
    # ... and with play: soft_ratio times that stiffness within +-gap_m, the full outside
    "joint_play": {"actuator": INT, "gap_m": NUM, "f_hz": NUM, "zeta": NUM,
                   "soft_ratio": NUM},
}
# effects only the MuJoCo plant has (the native plant refuses them)
MUJOCO_ONLY = ("mount_compliance", "joint_play")
# keys an effect may leave out (the default is named in the comment)
EFFECTS_OPTIONAL: dict[str, dict[str, str]] = {
    # the modal mass of the MuJoCo plant's structural mode (default plant.structural_mode_
    # mass_kg); the native plant's mode is a filter on the reading and has no mass
    "structural_mode": {"mass_kg": NUM},
}
PLANT_MODELS = ("native", "mujoco")
NON_NEGATIVE = {"accel_noise_m_s2", "gyro_noise_rad_s", "accel_lsb_m_s2", "gyro_lsb_rad_s",
                "force_noise_N", "jitter_ms", "dropout_probability", "roughness_m",
                "amplitude_N", "start_s", "zeta", "delay_s", "amplitude", "phase_rad",
                "torque_Nm"}
SIGNED = {"clock_offset_s", "clock_drift_ppm", "gain", "cubic_ratio"}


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


def _check(where: str, key: str, kind: str, value: Any) -> Any:
    def bad(msg):
        return InputError(f"{where}: key '{key}': {msg} (got {value!r})")

    leaf = key.rsplit(".", 1)[-1]
    if kind == STR:
        if not isinstance(value, str):
            raise bad("must be a string")
        return value
    if kind == INT:
        if not isinstance(value, int) or isinstance(value, bool):
            raise bad("must be an integer")
        return value
    if kind == NUM:
        if not isinstance(value, (int, float)) or isinstance(value, bool):
            raise bad("must be a number")
        if leaf in NON_NEGATIVE and value < 0:
            raise bad("must be >= 0")
        if leaf not in NON_NEGATIVE and leaf not in SIGNED and value <= 0:
            raise bad("must be > 0")
        return float(value)
    if kind == VEC3:
        if (not isinstance(value, list) or len(value) != 3
                or not all(isinstance(v, (int, float)) for v in value)):
            raise bad("must be a list of three numbers")
        return [float(v) for v in value]
    if kind == AXES:
        values = value if isinstance(value, list) else [value] * 3
        if len(values) != 3:
            raise bad("must be a number or a list of three (alpha_b, beta_b, gamma_b)")
        return [_check(where, key, NUM, v) for v in values]
    if kind == LIST:
        if not isinstance(value, list):
            raise bad("must be a list")
        return value
    raise AssertionError(kind)


def _validate(raw: dict, where: str) -> Scenario:
    if raw.get("schema") != SCENARIO_SCHEMA:
        raise InputError(f"{where}: key 'schema': expected {SCENARIO_SCHEMA!r}, "
                         f"got {raw.get('schema')!r}")
    values: dict[str, dict[str, Any]] = {}
    for section, keys in SCHEMA.items():
        sec = section_table(raw, section, keys, where)
        values[section] = {k: _check(where, f"{section}.{k}", kind, sec[k])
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
        effects[name] = {k: _check(where, f"effects.{name}.{k}", kind, eff[k])
                         for k, kind in keys.items()}
    for key in raw:
        if key not in (*SCHEMA, "effects", "schema", "name", "seed"):
            raise InputError(f"{where}: unknown key '{key}'")
    _check_semantics(values, effects, where)
    return Scenario(str(raw.get("name", where)), int(raw.get("seed", 0)), values, effects,
                    where)


def _check_semantics(v: dict, effects: dict, where: str) -> None:
    if v["plant"]["drive"] not in ("pi", "ideal"):
        raise InputError(f"{where}: key 'plant.drive': 'pi' or 'ideal'")
    if v["plant"]["model"] not in PLANT_MODELS:
        raise InputError(f"{where}: key 'plant.model': {' or '.join(map(repr, PLANT_MODELS))}"
                         f" (got {v['plant']['model']!r})")
    if v["sensors"]["batch_samples"] < 1:
        raise InputError(f"{where}: key 'sensors.batch_samples': must be >= 1")
    if v["bridge"]["dropout_probability"] >= 1:
        raise InputError(f"{where}: key 'bridge.dropout_probability': must be < 1")
    for k, trip in enumerate(v["ride"]["trips"]):
        if (not isinstance(trip, list) or len(trip) != 5
                or not all(isinstance(x, (int, float)) for x in trip)
                or min(trip[2:]) <= 0 or trip[1] == 0):
            raise InputError(f"{where}: key 'ride.trips': trip {k + 1} must be "
                             "[start_s, distance_m (!= 0), v_max, a_max, j_max (> 0)]")
    if v["excitation"]["actuator"] not in (1, 2):
        raise InputError(f"{where}: key 'excitation.actuator': 1 or 2")
    for k, block in enumerate(v["excitation"]["program"]):
        if (not isinstance(block, list) or len(block) != 2 or block[0] not in (1, 2)
                or not isinstance(block[1], (int, float)) or block[1] < 0):
            raise InputError(f"{where}: key 'excitation.program': block {k + 1} must be "
                             "[actuator (1 or 2), amplitude_N (>= 0)]")
    _check_mount(v, effects, where)
    if "delay" in effects and effects["delay"]["stream"] not in ("cabin", "sledge",
                                                                 "actuator"):
        raise InputError(f"{where}: key 'effects.delay.stream': cabin, sledge or actuator")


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
    for name in mount:
        if effects[name]["actuator"] not in (1, 2):
            raise InputError(f"{where}: key 'effects.{name}.actuator': 1 or 2")
    if "joint_play" in effects and effects["joint_play"]["soft_ratio"] >= 1:
        raise InputError(f"{where}: key 'effects.joint_play.soft_ratio': must be < 1 "
                         "(the spring within the play is the softer)")
