"""Parameter sets: load, validate and derive the model geometry.

A parameter set is a TOML file under ``config/`` (the default is
``config/multi_rottweil.toml``: Table 1 of the paper plus the values the paper does not
give, each marked "chosen"). Loading checks every key against :data:`SCHEMA` (known keys
only, types, units in the key names, positive masses and stiffnesses, positive definite
inertias) and raises :class:`~twin.errors.InputError` naming the file and the key.

A well-formed set is not yet one the twin can use: :func:`check_admissible` (the one
check of every entry point: :func:`load`, so every ``--params``, ``PUT /api/params`` and
an adopted identification result) adds the per-key bounds of
``config/params_bounds.toml`` (:func:`load_bounds`, :func:`check_bounds`), then what the
model says of the set (:mod:`twin.params_admissible`). :meth:`Params.replace` and
:func:`from_tree` check the form only: model experiments (twice the gravity, no damping)
and the identification's trial sets go through them.

The loaded :class:`Params` holds the raw values and the derived points of the mechanism
(docs/model.md, "Points"), so no part of the code retypes a number from Table 1.
"""

from __future__ import annotations

import copy
import difflib
import fnmatch
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from twin import resources
from twin.errors import InputError
from twin.tomlconfig import (
    Integer,
    Kind,
    ListOf,
    Number,
    Text,
    Vector,
    is_finite_number,
    read_toml,
)

SCHEMA_NAME = "multi-twin.params.v1"


def config_dir() -> Path:
    """The folder of parameter sets and scenarios (:func:`twin.resources.config_dir`:
    ``$TWIN_CONFIG_DIR``, the checkout's ``config/`` or the installed copy)."""
    return resources.config_dir()


def default_params_path() -> Path:
    return config_dir() / "multi_rottweil.toml"


@dataclass(frozen=True)
class Spec:
    """What one key holds: its kind, its unit, whether the paper gives it."""

    kind: str  # "float", "vec3", "int", "signs2", "str", "points"
    unit: str
    source: str  # "table1" or "chosen"
    positive: bool = False
    inertia: bool = False
    description: str = ""


T1, CH = "table1", "chosen"

SCHEMA: dict[str, Spec] = {
    "schema": Spec("str", "", "meta"),
    "name": Spec("str", "", "meta"),
    "geometry.O_to_Bs_m": Spec("vec3", "m", T1, description="O -> B_s"),
    "geometry.O_to_Cs_m": Spec("vec3", "m", T1, description="O -> C_s"),
    "geometry.Bs_to_Cs_m": Spec("vec3", "m", T1, description="B_s -> C_s"),
    "geometry.Bs_to_Cbc_m": Spec("vec3", "m", T1, description="B_s -> C_bc"),
    "geometry.P0_to_Cbc_m": Spec("vec3", "m", T1, description="P_0 -> C_bc"),
    "geometry.Bs_to_Be_m": Spec("vec3", "m", T1, description="B_s -> B_e (|y|, |z|)"),
    "geometry.Ceu_to_Be_m": Spec("vec3", "m", T1, description="C_eu -> B_e"),
    "geometry.Eb_to_Ceu_m": Spec("vec3", "m", T1, description="E_b -> C_eu"),
    "geometry.Cel_to_Es_m": Spec("vec3", "m", T1, description="C_el -> E_s"),
    "geometry.Se_to_Cel_m": Spec("vec3", "m", T1, description="S_e -> C_el (|y|)"),
    "signs.Bs_to_Be_z": Spec("int", "", CH, description="sign of z in B_s -> B_e"),
    "signs.actuator_side_y": Spec("signs2", "", CH, description="y side of actuators 1, 2"),
    "bearing.c_Nm_per_rad": Spec("vec3", "N m/rad", T1, positive=True,
                                 description="torsional stiffness at B_s about x, y, z"),
    "bearing.d_Nms_per_rad": Spec("vec3", "N m s/rad", T1, positive=True,
                                  description="torsional damping at B_s about x, y, z"),
    "gravity.g_m_per_s2": Spec("float", "m/s^2", T1, positive=True),
    "bodies.frame_cabin.mass_kg": Spec("float", "kg", T1, positive=True),
    "bodies.frame_cabin.inertia_kgm2": Spec("vec3", "kg m^2", T1, inertia=True),
    "bodies.actuator_active.mass_kg": Spec("float", "kg", T1, positive=True),
    "bodies.actuator_active.inertia_kgm2": Spec("vec3", "kg m^2", T1, inertia=True),
    "bodies.actuator_passive.mass_kg": Spec("float", "kg", T1, positive=True),
    "bodies.actuator_passive.inertia_kgm2": Spec("vec3", "kg m^2", T1, inertia=True),
    "bodies.sledge.mass_kg": Spec("float", "kg", CH, positive=True),
    "bodies.sledge.inertia_kgm2": Spec("vec3", "kg m^2", CH, inertia=True),
    "guide.x_rollers_at_m": Spec("points", "m", CH, description="x-acting rollers, from C_s"),
    "guide.y_rollers_at_m": Spec("points", "m", CH, description="y-acting rollers, from C_s"),
    "guide.k_N_per_m": Spec("float", "N/m", CH, positive=True),
    "guide.d_Ns_per_m": Spec("float", "N s/m", CH, positive=True),
    "propulsion.k_z_N_per_m": Spec("float", "N/m", CH, positive=True),
    "propulsion.d_z_Ns_per_m": Spec("float", "N s/m", CH, positive=True),
    "actuator.stroke_axis": Spec("str", "", CH),
    "actuator.force_sign": Spec("int", "", CH),
    "imu.cabin.offset_from_P0_m": Spec("vec3", "m", CH),
    "imu.cabin.mount_rpy_rad": Spec("vec3", "rad", CH),
    "imu.sledge.offset_from_Cs_m": Spec("vec3", "m", CH),
    "imu.sledge.mount_rpy_rad": Spec("vec3", "rad", CH),
    "pmlsm.L_dq_H": Spec("float", "H", T1, positive=True),
    "pmlsm.R_s_ohm": Spec("float", "ohm", T1, positive=True),
    "pmlsm.lambda_af_Vs": Spec("float", "V s", T1, positive=True),
    "pmlsm.pole_pitch_m": Spec("float", "m", T1, positive=True),
    "pmlsm.pole_pairs": Spec("int", "", T1, positive=True),
    "current_control.loop_rate_hz": Spec("float", "Hz", CH, positive=True),
    "current_control.bandwidth_hz": Spec("float", "Hz", CH, positive=True),
    "current_control.u_max_V": Spec("float", "V", CH, positive=True),
}

# Dampings may be zero (the energy test sets them so); stiffnesses and masses may not.
ZERO_ALLOWED = {"bearing.d_Nms_per_rad", "guide.d_Ns_per_m", "propulsion.d_z_Ns_per_m"}


def _flatten(tree: dict, prefix: str = "") -> dict[str, Any]:
    flat = {}
    for key, value in tree.items():
        path = f"{prefix}{key}"
        if isinstance(value, dict):
            flat.update(_flatten(value, path + "."))
        else:
            flat[path] = value
    return flat


def _unflatten(flat: dict[str, Any]) -> dict:
    tree: dict = {}
    for path, value in flat.items():
        node = tree
        *parents, leaf = path.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return tree


def value_kind(key: str, spec: Spec) -> Kind:
    """The :mod:`twin.tomlconfig` kind that checks key ``key`` of shape ``spec.kind``."""
    number = Number(("non_negative" if key in ZERO_ALLOWED else "positive")
                    if spec.positive else "any")
    sign = Integer(choices=(-1, 1))
    return {"str": Text(), "int": Integer(minimum=1) if spec.positive else sign,
            "signs2": Vector(2, sign), "float": number, "vec3": Vector(3, number),
            "points": ListOf(Vector(3), min_len=1)}[spec.kind]


def _check_value(where: str, key: str, spec: Spec, value: Any) -> Any:
    out = value_kind(key, spec).check(value, f"{where}: key '{key}'")
    if spec.inertia:
        _check_inertia(where, key, out)
    return out


def _check_inertia(where: str, key: str, diag: list[float]) -> None:
    """Principal moments must be positive and keep the triangle inequality, but for a
    rounding: Table 1's passive actuator part breaks I_xx + I_yy >= I_zz by 0.001
    kg m^2 (docs/model.md). Up to 1 % is accepted and kept as a note on the set
    (:attr:`Params.notes`); more is an error."""
    if any(v <= 0 for v in diag):
        raise InputError(f"{where}: key '{key}': inertia must be positive definite "
                         f"(principal moments > 0, got {diag})")
    excess = _triangle_excess(diag)
    if excess > 0.01 * max(diag):
        raise InputError(f"{where}: key '{key}': principal moments {diag} break the "
                         f"triangle inequality by {excess:.4g} kg m^2: not a rigid body")


def _triangle_excess(diag: list[float]) -> float:
    """How far principal moments break the triangle inequality (kg m^2; <= 0: not)."""
    a, b, c = diag
    return max(a - b - c, b - a - c, c - a - b)


BOUNDS_SCHEMA_NAME = "multi-twin.params-bounds.v1"
BOUND_LIMITS = ("min", "max", "abs_max")


def bounds_path() -> Path:
    return config_dir() / "params_bounds.toml"


def _bounded(spec: Spec) -> bool:
    """Keys that need a bound: every number but the +-1 signs."""
    return spec.kind in ("float", "vec3", "points") or (spec.kind == "int" and spec.positive)


@dataclass(frozen=True)
class Bounds:
    """``config/params_bounds.toml``: the per-key bounds (``per_key[key]``: the limits and
    the entry they come from) and the model's sections (``section[name][key]``)."""

    path: str
    per_key: dict[str, tuple[str, dict[str, float]]]
    section: dict[str, dict[str, float]]


def load_bounds(path: str | Path | None = None) -> Bounds:
    """Read the bounds file and check it covers every numeric key of :data:`SCHEMA`
    exactly once (an exact key wins over a pattern), so no key goes unbounded."""
    from twin.tomlconfig import validate_sections

    path = Path(path) if path is not None else bounds_path()
    where = resources.shown(path)  # named relative to the project: the API shows it
    raw = read_toml(path)
    if raw.get("schema") != BOUNDS_SCHEMA_NAME:
        raise InputError(f"{where}: key 'schema': expected {BOUNDS_SCHEMA_NAME!r}")
    entries = raw.get("bounds")
    if not isinstance(entries, dict) or not entries:
        raise InputError(f"{where}: missing section [bounds]")
    for pattern, limits in entries.items():
        if (not isinstance(limits, dict) or not limits or set(limits) - set(BOUND_LIMITS)
                or not all(map(is_finite_number, limits.values()))
                or limits.get("min", -np.inf) > limits.get("max", np.inf)):
            raise InputError(f"{where}: bound '{pattern}': give finite min <= max and/or "
                             f"abs_max (got {limits!r})")
        if not any(fnmatch.fnmatchcase(k, pattern) for k in SCHEMA):
            raise InputError(f"{where}: bound '{pattern}' matches no parameter key")
    per_key = {}
    for key in (k for k, spec in SCHEMA.items() if _bounded(spec)):
        hits = [key] if key in entries else [p for p in entries if fnmatch.fnmatchcase(key, p)]
        if len(hits) != 1:
            raise InputError(f"{where}: key '{key}' is matched by {len(hits)} bounds "
                             f"({', '.join(hits) or 'none'}): give exactly one")
        per_key[key] = (hits[0], {k: float(v) for k, v in entries[hits[0]].items()})
    model = {"actuators": {"min_lateral_distance_m": Number()},
             "equilibrium": {"max_static_tilt_rad": Number()},
             "modes": {"f_min_hz": Number(), "f_max_hz": Number(), "zeta_min": Number()}}
    section = validate_sections(raw, model, where, extra_top_level=("schema", "bounds"))
    return Bounds(where, per_key, section)


def _check_bound(where: str, key: str, spec: Spec, value: Any, pattern: str,
                 limits: dict[str, float], bounds_where: str) -> None:
    """Every component of a checked value within the key's bound; the error names the
    key, the component, the limit and where it is set."""
    comps = ([((), value)] if not isinstance(value, list) else
             [((i,), v) for i, v in enumerate(value)] if spec.kind != "points" else
             [((i, j), c) for i, p in enumerate(value) for j, c in enumerate(p)])
    for index, v in comps:
        broken = (("min", v < limits.get("min", -np.inf)),
                  ("max", v > limits.get("max", np.inf)),
                  ("abs_max", abs(v) > limits.get("abs_max", np.inf)))
        for name, failed in broken:
            if failed:
                part = "".join(f"[{i}]" for i in index)
                side = {"min": "below", "max": "above", "abs_max": "in magnitude above"}[name]
                raise InputError(
                    f"{where}: key '{key}'{part}: {v:g} {spec.unit} is {side} the bound "
                    f"{name} = {limits[name]:g} {spec.unit} ('{pattern}' in {bounds_where})")


def check_bounds(values: dict[str, Any], where: str, bounds: Bounds | None = None) -> None:
    """The cheap first part of :func:`check_admissible`: every numeric key of a
    validated set within its bound, before any model is built."""
    bounds = bounds if bounds is not None else load_bounds()
    for key, (pattern, limits) in bounds.per_key.items():
        _check_bound(where, key, SCHEMA[key], values[key], pattern, limits, bounds.path)


def check_admissible(params: Params, where: str | None = None):
    """Refuse (InputError naming the key and the bound) a set the twin cannot use; see
    :func:`twin.params_admissible.check`, which this is."""
    from twin.params_admissible import check

    return check(params, where)


def validate(raw: dict, where: str) -> dict[str, Any]:
    """Check a parsed parameter tree; return it flat (``"section.key": value``)."""
    flat = _flatten(raw)
    for key in flat:
        if key not in SCHEMA:
            hint = difflib.get_close_matches(key, SCHEMA, n=1)
            more = f" (did you mean '{hint[0]}'?)" if hint else ""
            raise InputError(f"{where}: unknown key '{key}'{more}")
    missing = [k for k in SCHEMA if k not in flat]
    if missing:
        raise InputError(f"{where}: missing key '{missing[0]}'"
                         + (f" and {len(missing) - 1} more" if len(missing) > 1 else ""))
    if flat["schema"] != SCHEMA_NAME:
        raise InputError(f"{where}: key 'schema': expected {SCHEMA_NAME!r}, got {flat['schema']!r}")
    checked = {key: _check_value(where, key, SCHEMA[key], value) for key, value in flat.items()}
    if checked["actuator.stroke_axis"] != "x":
        raise InputError(f"{where}: key 'actuator.stroke_axis': only 'x' is modelled "
                         f"(got {checked['actuator.stroke_axis']!r})")
    implied = np.subtract(checked["geometry.O_to_Cs_m"], checked["geometry.O_to_Bs_m"])
    if not np.allclose(implied, checked["geometry.Bs_to_Cs_m"], atol=1e-9):
        raise InputError(f"{where}: key 'geometry.Bs_to_Cs_m': {checked['geometry.Bs_to_Cs_m']} "
                         f"contradicts O_to_Cs_m - O_to_Bs_m = {implied.tolist()}")
    return checked


@dataclass
class Params:
    """A validated parameter set with the derived mechanism points (O axes at rest).

    Attributes are SI. ``values`` is the flat ``"section.key": value`` mapping as in the file.
    """

    values: dict[str, Any]
    source: str = "<memory>"
    points: dict[str, np.ndarray] = field(init=False)

    def __post_init__(self) -> None:
        self.points = derive_points(self.values)

    def __getitem__(self, key: str) -> Any:
        return self.values[key]

    @property
    def notes(self) -> list[str]:
        """What validation accepted but a reader of the set should know: principal
        moments that break the triangle inequality by a rounding (:func:`_check_inertia`).
        The command line tells them once (``twin: warning: ...``), ``twin params show``
        lists them."""
        return [f"{self.source}: key '{key}': principal moments {self.values[key]} break "
                f"the triangle inequality by {excess:.3g} kg m^2 (a rounding; accepted)"
                for key, spec in SCHEMA.items()
                if spec.inertia and (excess := _triangle_excess(self.values[key])) > 0]

    def replace(self, **updates: Any) -> Params:
        """A copy with some flat keys changed (validated again)."""
        flat = copy.deepcopy(self.values)
        for key, value in updates.items():
            key = key.replace("__", ".")
            if key not in SCHEMA:
                raise InputError(f"{self.source}: unknown key '{key}'")
            flat[key] = value
        return Params(validate(_unflatten(flat), self.source), self.source)

    def shifted(self, changes: dict[str, float], validate_set: bool = False) -> Params:
        """A copy with entries moved by absolute SI ``changes``, keyed ``"section.key"``
        for a number or ``"section.key[i]"`` for one entry of a vector.

        A move of the frame-and-cabin's centre of gravity (``geometry.Bs_to_Cbc_m[i]``)
        moves ``geometry.P0_to_Cbc_m[i]`` alike: the cabin floor P_0, where the cabin
        IMU sits, stays where it is. Unvalidated (a fit's small steps) unless
        ``validate_set``; then an impossible set is an InputError.
        """
        flat = copy.deepcopy(self.values)
        for name, change in changes.items():
            key, index = parse_entry(name)
            if key not in SCHEMA:
                raise InputError(f"{self.source}: unknown key '{key}'")
            moved = [key] + (["geometry.P0_to_Cbc_m"] if key == "geometry.Bs_to_Cbc_m" else [])
            for k in moved:
                if index is None:
                    flat[k] = flat[k] + change
                else:
                    flat[k] = list(flat[k])
                    flat[k][index] = flat[k][index] + change
        if validate_set:
            return Params(validate(_unflatten(flat), self.source), self.source)
        return Params(flat, self.source)

    def entry(self, name: str) -> float:
        """The value of ``"section.key"`` or ``"section.key[i]"`` (see :meth:`shifted`)."""
        key, index = parse_entry(name)
        return float(self.values[key] if index is None else self.values[key][index])

    def to_tree(self) -> dict:
        return _unflatten(copy.deepcopy(self.values))

    def describe(self) -> list[dict]:
        """Every key with its value, unit and whether the paper gives it or it is chosen."""
        return [{"key": k, "value": v, "unit": SCHEMA[k].unit, "source": SCHEMA[k].source,
                 "description": SCHEMA[k].description}
                for k, v in self.values.items() if SCHEMA[k].source != "meta"]

    @property
    def g(self) -> float:
        return self.values["gravity.g_m_per_s2"]


def parse_entry(name: str) -> tuple[str, int | None]:
    """``"section.key[i]"`` -> ("section.key", i); ``"section.key"`` -> (key, None)."""
    if name.endswith("]") and "[" in name:
        key, index = name[:-1].split("[", 1)
        if not index.isdigit():
            raise InputError(f"parameter entry {name!r}: the index must be a number")
        return key, int(index)
    return name, None


def derive_points(v: dict[str, Any]) -> dict[str, np.ndarray]:
    """The mechanism's points in O at rest (docs/model.md "Points"), and body-frame offsets.

    Keys ending in ``_O`` are positions in O; the others are vectors in the axes of the
    body named, with all bodies undeflected (so the axes coincide with O's).
    Actuator-dependent entries carry the actuator number 1 or 2.
    """
    a = np.asarray
    pts: dict[str, np.ndarray] = {}
    Bs = a(v["geometry.O_to_Bs_m"])
    Cs = a(v["geometry.O_to_Cs_m"])
    pts["Bs_O"], pts["Cs_O"] = Bs, Cs
    pts["Cs_to_Bs"] = Bs - Cs
    pts["Bs_to_Cbc"] = a(v["geometry.Bs_to_Cbc_m"])
    pts["Bs_to_P0"] = pts["Bs_to_Cbc"] - a(v["geometry.P0_to_Cbc_m"])
    pts["Bs_to_Pimu"] = pts["Bs_to_P0"] + a(v["imu.cabin.offset_from_P0_m"])
    pts["Cs_to_Su"] = a(v["imu.sledge.offset_from_Cs_m"])
    zsign = v["signs.Bs_to_Be_z"]
    Be_mag = a(v["geometry.Bs_to_Be_m"])
    Se_Cel_mag = a(v["geometry.Se_to_Cel_m"])
    Ceu_Be = a(v["geometry.Ceu_to_Be_m"])
    Eb_Ceu = a(v["geometry.Eb_to_Ceu_m"])
    Cel_Es = a(v["geometry.Cel_to_Es_m"])
    for i, side in zip((1, 2), v["signs.actuator_side_y"], strict=True):
        Be = np.array([Be_mag[0], side * Be_mag[1], zsign * Be_mag[2]])
        pts[f"Bs_to_Be{i}"] = Be
        # passive part eu: C_eu = B_e - (C_eu -> B_e); E_b = C_eu - (E_b -> C_eu)
        Be_to_Ceu = -Ceu_Be
        Be_to_Eb = Be_to_Ceu - Eb_Ceu
        # active part el at stroke l = 0: E_s = E_b; C_el = E_s - (C_el -> E_s)
        Be_to_Cel = Be_to_Eb - Cel_Es
        Se_to_Cel = np.array([Se_Cel_mag[0], side * Se_Cel_mag[1], Se_Cel_mag[2]])
        Be_to_Se = Be_to_Cel - Se_to_Cel
        pts[f"Be_to_Ceu{i}"] = Be_to_Ceu
        pts[f"Be_to_Cel{i}"] = Be_to_Cel
        pts[f"Be_to_Se{i}"] = Be_to_Se
        pts[f"Be{i}_O"] = Bs + Be
        pts[f"Se{i}_O"] = Bs + Be + Be_to_Se
    pts["Cbc_O"] = Bs + pts["Bs_to_Cbc"]
    pts["P0_O"] = Bs + pts["Bs_to_P0"]
    pts["Su_O"] = Cs + pts["Cs_to_Su"]
    return pts


def load(path: str | Path | None = None) -> Params:
    """Load and validate a parameter set (default: ``config/multi_rottweil.toml``) and
    refuse it unless it is admissible (:func:`check_admissible`)."""
    path = Path(path) if path is not None else default_params_path()
    params = Params(validate(read_toml(path), str(path)), str(path))
    check_admissible(params)
    return params


def from_tree(tree: dict, where: str = "<parameters>") -> Params:
    """Validate a nested mapping (as parsed from TOML or JSON) into :class:`Params`: the
    form only, as :meth:`Params.replace` (the server's stored versions are read with it;
    a new set is judged by :func:`check_admissible` before it is stored)."""
    return Params(validate(tree, where), where)
