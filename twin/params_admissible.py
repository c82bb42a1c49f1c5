"""Physical admissibility of a parameter set: can the twin use it?

:func:`check` is the one check of every entry point (:func:`twin.params.load`, so every
``--params`` of the command line, ``PUT /api/params`` and an adopted identification
result, both through :meth:`twin.server.params_store.ParamsStore.update`). A set that
fails raises :class:`~twin.errors.InputError` naming the key and the bound; the caller
then keeps the set it had. The bounds are parameters in ``config/params_bounds.toml``.

In order, cheapest first, so a silly magnitude is refused before any model is built:

1. every numeric key within its bound (:func:`twin.params.check_bounds`);
2. the two actuators on opposite sides of the bearing B_s in y and away from it (their
   attachment points B_e and rail points S_e, ``[actuators]``);
3. the current loop's bandwidth below what its digital PI allows
   (:class:`twin.model.pmlsm.CurrentControlledDrive` checks it itself);
4. what the 3-DOF twin model says (computed once per set and cached): a static
   equilibrium under gravity that the model finds, tilting the frame at most
   ``[equilibrium] max_static_tilt_rad``; a positive definite mass matrix and a stable
   (positive definite) stiffness there; every mode oscillating, each natural frequency
   within ``[modes] f_min_hz .. f_max_hz`` and each damping ratio at least ``zeta_min``.
"""

from __future__ import annotations

import json
import threading
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from twin import params as params_mod
from twin.errors import InputError

C_KEY, D_KEY = "bearing.c_Nm_per_rad", "bearing.d_Nms_per_rad"
CACHE_SIZE = 32  # sets whose model facts are kept (a server sees a handful)


@dataclass(frozen=True)
class ModelFacts:
    """What the twin model says of one set, before any bound is applied."""

    coordinates: tuple[str, ...]
    failure: str | None  # why the model could not be built or found no equilibrium
    equilibrium_rad: tuple[float, ...] = ()
    mass_eigenvalues: tuple[float, ...] = ()       # of M_lin (symmetric part)
    stiffness_eigenvalues: tuple[float, ...] = ()  # of K_lin (symmetric part)
    modes: tuple[tuple[float, float, int], ...] = ()  # f_hz, zeta, dominant coordinate


@dataclass(frozen=True)
class Admissible:
    """The verdict on an admissible set: its equilibrium and modes (for the record)."""

    equilibrium_rad: dict[str, float]
    modes: list[dict[str, float]]


_cache: OrderedDict[str, ModelFacts] = OrderedDict()
_cache_lock = threading.Lock()


def check(params: params_mod.Params, where: str | None = None,
          bounds: params_mod.Bounds | None = None) -> Admissible:
    """Refuse a set the twin cannot use (InputError naming the key and the bound, each
    message prefixed with ``where``, default the set's source); else its equilibrium
    and modes."""
    where = where or params.source
    bounds = bounds if bounds is not None else params_mod.load_bounds()
    params_mod.check_bounds(params.values, where, bounds)
    _check_actuator_sides(params, where, bounds)
    _check_current_loop(params, where)
    facts = model_facts(params)
    return _judge(facts, where, bounds)


def _check_actuator_sides(params: params_mod.Params, where: str,
                          bounds: params_mod.Bounds) -> None:
    """B_e and S_e of actuators 1 and 2 on opposite sides of B_s in y, each at least
    ``min_lateral_distance_m`` from it, each actuator's two on its own side: only their
    lever arms in y make the two forces (along x) act differently on gamma_b and
    beta_b."""
    d_min = bounds.section["actuators"]["min_lateral_distance_m"]
    rule = (f"the bound: opposite sides in y, each at least min_lateral_distance_m = "
            f"{d_min:g} m from B_s ([actuators] in {bounds.path})")
    pts = params.points
    y_bs = pts["Bs_O"][1]
    # B_e's y is set by the sides and B_s -> B_e; S_e's by those less S_e -> C_el's
    for point, name, key, side_key in (
            ("Be", "B_e", "geometry.Bs_to_Be_m", "'signs.actuator_side_y'"),
            ("Se", "S_e", "geometry.Se_to_Cel_m", "'geometry.Se_to_Cel_m'[1]")):
        y = [float(pts[f"{point}{i}_O"][1] - y_bs) for i in (1, 2)]
        if np.sign(y[0]) * np.sign(y[1]) >= 0 and min(map(abs, y)) > 0:
            raise InputError(f"{where}: key {side_key}: both actuators' {name} lie on "
                             f"the same side of the bearing B_s (y = {y[0]:.3g}, "
                             f"{y[1]:.3g} m from it); {rule}")
        for i, yi in enumerate(y, start=1):
            if abs(yi) < d_min:
                raise InputError(f"{where}: key '{key}'[1]: actuator {i}'s {name} is "
                                 f"{abs(yi):.3g} m from the bearing B_s in y; {rule}")
    for i in (1, 2):  # an actuator does not cross the bearing's x-z plane
        y_be, y_se = (float(pts[f"{p}{i}_O"][1] - y_bs) for p in ("Be", "Se"))
        if y_be * y_se < 0:
            raise InputError(f"{where}: key 'geometry.Se_to_Cel_m'[1]: actuator {i}'s S_e "
                             f"(y = {y_se:.3g} m) is on the other side of the bearing B_s "
                             f"than its B_e (y = {y_be:.3g} m); {rule}")


def _check_current_loop(params: params_mod.Params, where: str) -> None:
    """The digital PI current loop must be realisable at its rate (the drive's own rule)."""
    from twin.model.pmlsm import CurrentControlledDrive

    try:
        CurrentControlledDrive.from_params(params)
    except InputError as exc:
        raise InputError(f"{where}: key 'current_control.bandwidth_hz': {exc}") from None


def model_facts(params: params_mod.Params) -> ModelFacts:
    """The twin model's equilibrium, M_lin, K_lin and modes of a set, computed once per
    set (cached by its values: a server asks again at each activation and adoption)."""
    key = json.dumps(params.values, sort_keys=True)
    with _cache_lock:
        if key in _cache:
            _cache.move_to_end(key)
            return _cache[key]
    facts = _compute(params)
    with _cache_lock:
        _cache[key] = facts
        while len(_cache) > CACHE_SIZE:
            _cache.popitem(last=False)
    return facts


def _compute(params: params_mod.Params) -> ModelFacts:
    from twin.model.car import COORDINATES, CarModel
    from twin.model.linear import linearize

    coords = COORDINATES["twin"]
    try:
        with np.errstate(all="ignore"):
            model = CarModel(params, "twin")
            x_eq = model.equilibrium()
            if not np.all(np.isfinite(x_eq)):
                return ModelFacts(coords, "the equilibrium is not finite")
            lin = linearize(model, x_eq=x_eq)
            if not all(np.all(np.isfinite(a)) for a in (lin.M, lin.K, lin.D)):
                return ModelFacts(coords, "the linearization is not finite")
            modes = lin.modes()
    except InputError as exc:
        return ModelFacts(coords, _one_line(str(exc).removeprefix(f"{params.source}: ")))
    except (ArithmeticError, ValueError, np.linalg.LinAlgError) as exc:
        return ModelFacts(coords, _one_line(f"the model cannot be evaluated ({exc})"))
    n = len(coords)
    return ModelFacts(
        coords, None, tuple(float(v) for v in x_eq[:n]),
        tuple(np.linalg.eigvalsh(0.5 * (lin.M + lin.M.T)).tolist()),
        tuple(np.linalg.eigvalsh(0.5 * (lin.K + lin.K.T)).tolist()),
        tuple((float(m.f_hz), float(m.zeta), int(np.argmax(np.abs(m.shape))))
              for m in modes))


def _one_line(text: str) -> str:
    """A solver's message may span lines; an error message may not."""
    return " ".join(text.split())


def _judge(facts: ModelFacts, where: str, bounds: params_mod.Bounds) -> Admissible:
    """The model's facts against ``[equilibrium]`` and ``[modes]``; the error names the
    bearing key (and component) that sets the failing quantity."""
    coords, n = facts.coordinates, len(facts.coordinates)
    if facts.failure is not None:
        raise InputError(f"{where}: key '{C_KEY}': the twin model under gravity: "
                         f"{facts.failure}; the bound: a static equilibrium the model "
                         f"finds (the bearing must carry the frame)")
    eq_b = bounds.section["equilibrium"]
    tilt_max = eq_b["max_static_tilt_rad"]
    for j, angle in enumerate(facts.equilibrium_rad):
        if abs(angle) > tilt_max:
            raise InputError(f"{where}: key '{C_KEY}'[{j}]: the static equilibrium tilts "
                             f"{coords[j]} by {angle:.3g} rad, above the bound "
                             f"max_static_tilt_rad = {tilt_max:g} rad ([equilibrium] in "
                             f"{bounds.path})")
    if min(facts.mass_eigenvalues) <= 0:
        raise InputError(f"{where}: keys 'bodies.*': the mass matrix at the equilibrium "
                         f"is not positive definite (eigenvalues "
                         f"{[f'{v:.3g}' for v in facts.mass_eigenvalues]} kg m^2)")
    if min(facts.stiffness_eigenvalues) <= 0:
        raise InputError(f"{where}: key '{C_KEY}': the static equilibrium is unstable "
                         f"(K_lin eigenvalues "
                         f"{[f'{v:.3g}' for v in facts.stiffness_eigenvalues]} N m/rad, "
                         f"the bound: all > 0): gravity's moment exceeds the bearing's")
    m_b = bounds.section["modes"]
    if len(facts.modes) != n:
        raise InputError(f"{where}: key '{D_KEY}': only {len(facts.modes)} of the {n} "
                         f"modes oscillate (the others overdamped or unstable); every mode "
                         f"must ([modes] in {bounds.path})")
    for k, (f_hz, zeta, j) in enumerate(facts.modes, start=1):
        mode = f"mode {k} (mostly {coords[j]})"
        for name, bad, side in (("f_min_hz", f_hz < m_b["f_min_hz"], "below"),
                                ("f_max_hz", f_hz > m_b["f_max_hz"], "above")):
            if bad:
                raise InputError(f"{where}: key '{C_KEY}'[{j}]: {mode} at {f_hz:.4g} Hz "
                                 f"is {side} the bound {name} = {m_b[name]:g} Hz ([modes] "
                                 f"in {bounds.path})")
        if not zeta >= m_b["zeta_min"]:
            raise InputError(f"{where}: key '{D_KEY}'[{j}]: {mode} has damping ratio "
                             f"{zeta:.3g}, below the bound zeta_min = {m_b['zeta_min']:g} "
                             f"([modes] in {bounds.path})")
    return Admissible(dict(zip(coords, facts.equilibrium_rad, strict=True)),
                      [{"f_hz": f, "zeta": z} for f, z, _ in facts.modes])
