"""The cases of the gap diagnosis's blind check (``twin gap benchmark``): what is drawn.

Each case is an emulator recording with hidden effects of three kinds
(``config/gap_benchmark.toml``):

* an effect of the diagnosis's library (:data:`twin.gap.effects.EFFECT_NAMES`), none or
  two, switched on in the scenario's ``[effects]`` at a random strength;
* a ``parameter_error``: the plant runs on a changed parameter set, one bearing constant
  (``[strength.parameter_error]``) or one inertial or geometric parameter
  (``[parameter_draws]``: the frame-and-cabin mass, one principal moment of its inertia,
  one coordinate of its centre of gravity with the cabin IMU point P0 kept where it is,
  one coordinate of the actuators' attachment points). The truth holds the key, the
  index, the twin's and the plant's value and the change, in SI;
* an out-of-library effect (``[out_of_library]``, MuJoCo plant only): physics no
  candidate has, whose honest verdict is ``unexplained``. Its truth is the place where
  its signature is largest, computed from the plant itself (:func:`signature_place`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twin import params as params_mod
from twin.errors import InputError
from twin.gap import spectra
from twin.gap.data import AXES
from twin.gap.effects import EFFECT_NAMES
from twin.params import config_dir
from twin.tomlconfig import read_toml

BENCHMARK_SCHEMA = "multi-twin.gap-benchmark.v1"
BEARING_KEYS = ("bearing.c_Nm_per_rad", "bearing.d_Nms_per_rad")
PLANTS = ("mujoco", "native")
UNEXPLAINED = "unexplained"
SIZE_KEYS = ("per_effect", "none", "pairs", "inertial", "out_of_library")


@dataclass
class Case:
    """One recording to make: the hidden effects (emulator scenario form), a change of
    the plant's parameters (parameter_error), scenario overrides, and the labels."""

    name: str
    seed: int
    effects: dict = field(default_factory=dict)
    param_change: dict | None = None  # the truth of a parameter_error (draw_parameter)
    plant_overrides: dict = field(default_factory=dict)  # [plant] keys for this case
    label: list[str] = field(default_factory=list)
    truth: dict = field(default_factory=dict)


def load_benchmark_config(path=None) -> dict:
    """The benchmark settings (default ``config/gap_benchmark.toml``), checked."""
    path = path or config_dir() / "gap_benchmark.toml"
    raw = read_toml(path)
    if raw.get("schema") != BENCHMARK_SCHEMA:
        raise InputError(f"{path}: key 'schema': expected {BENCHMARK_SCHEMA!r}")
    for key in ("scenario", "duration_s", "seed", "plant", "sizes", "pairs", "strength",
                "parameter_draws", "out_of_library"):
        if key not in raw:
            raise InputError(f"{path}: missing key '{key}'")
    missing = [e for e in EFFECT_NAMES if e not in raw["strength"]]
    if missing:
        raise InputError(f"{path}: no [strength.{missing[0]}] section")
    for size, counts in raw["sizes"].items():
        absent = [k for k in SIZE_KEYS if k not in counts]
        if absent:
            raise InputError(f"{path}: [sizes.{size}] has no key '{absent[0]}'")
    return raw


def check_plant(plant: str) -> str:
    """``plant`` if it is one the benchmark can run on, else an InputError."""
    if plant not in PLANTS:
        raise InputError(f"--plant {plant!r}: choose from {', '.join(PLANTS)}")
    return plant


# ---- drawing -------------------------------------------------------------------------
def _uniform(rng, lo_hi) -> float:
    return float(rng.uniform(*lo_hi))


def _log_uniform(rng, lo_hi) -> float:
    return float(np.exp(rng.uniform(*np.log(lo_hi))))


def _sign(rng) -> float:
    return 1.0 if rng.random() < 0.5 else -1.0


def _parameter_truth(base: params_mod.Params, key: str, index: int | None, change: float
                     ) -> dict:
    """The truth of a parameter_error: key, index, the twin's and the plant's value."""
    value = base[key] if index is None else base[key][index]
    return {"key": key, "index": index,
            "name": key if index is None else f"{key}[{index}]",
            "twin": float(value), "plant": float(value + change), "change": float(change)}


def draw_bearing_error(s: dict, rng, base: params_mod.Params) -> dict:
    """One bearing constant changed by a relative amount of ``s["rel_change"]``."""
    key = BEARING_KEYS[int(rng.integers(len(BEARING_KEYS)))]
    index = int(rng.integers(3))
    rel = _sign(rng) * _uniform(rng, s["rel_change"])
    return _parameter_truth(base, key, index, rel * base[key][index])


def draw_inertial_error(draws: dict, rng, base: params_mod.Params) -> dict:
    """One inertial or geometric parameter of ``[parameter_draws]`` changed: relative
    (``rel``) or an absolute shift in metres (``abs_m``; the centre of gravity moves
    with P0 kept, :meth:`twin.params.Params.shifted`), of a vector one coordinate of
    ``indices`` (default: any)."""
    key = list(draws)[int(rng.integers(len(draws)))]
    d = draws[key]
    scalar = np.ndim(base[key]) == 0
    indices = d.get("indices", range(0 if scalar else len(base[key])))
    index = None if scalar else int(indices[int(rng.integers(len(indices)))])
    value = base[key] if scalar else base[key][index]
    if "rel" in d:
        change = _sign(rng) * _uniform(rng, d["rel"]) * value
    else:
        change = _sign(rng) * _uniform(rng, d["abs_m"])
    return _parameter_truth(base, key, index, change)


def plant_params(change: dict | None) -> params_mod.Params:
    """The plant's parameter set: config's, with a parameter_error's ``change`` moved
    (:meth:`twin.params.Params.shifted`: a centre of gravity with P0 kept); refused
    unless well formed and admissible (:func:`twin.params.check_admissible`)."""
    base = params_mod.load()
    if change is None:
        return base
    plant = base.shifted({change["name"]: change["change"]}, validate_set=True)
    plant.source = f"{base.source} with {change['name']} {change['change']:+.6g}"
    params_mod.check_admissible(plant)
    return plant


def draw_out_of_library(ool: dict, name: str, rng) -> dict:
    """The scenario parameters of out-of-library effect ``name`` (``[out_of_library]``)."""
    actuators = ool["actuators"]
    p = {"actuator": int(actuators[int(rng.integers(len(actuators)))])}
    for key, lo_hi in ool[name].items():
        p[key] = _log_uniform(rng, lo_hi) if key.endswith("_log") else _uniform(rng, lo_hi)
    return {k.removesuffix("_log"): v for k, v in p.items()}


def _draw(effect: str, s: dict, rng, fs_hz: float) -> tuple[dict, dict]:
    """(emulator effects, truth in the diagnosis's terms) of a library effect on the car."""
    sign = _sign(rng)
    if effect == "structural_mode":
        d = np.zeros(3)
        d[int(rng.integers(3))] = 1.0
        tilt = rng.normal(size=3)
        tilt -= (tilt @ d) * d
        d = d + np.tan(_uniform(rng, s["tilt_rad"])) * tilt / np.linalg.norm(tilt)
        p = {"f_hz": _log_uniform(rng, s["f_hz_log"]), "zeta": _uniform(rng, s["zeta"]),
             "gain": _uniform(rng, s["gain"]), "direction": (d / np.linalg.norm(d)).tolist()}
        return {effect: p}, dict(p)
    if effect == "actuator_lag":
        p = {"bandwidth_hz": _log_uniform(rng, s["bandwidth_hz_log"])}
        return {effect: p}, dict(p)
    if effect == "delay":
        stream = ("cabin", "actuator", "sledge")[int(rng.integers(3))]
        d = _uniform(rng, s["delay_s"])
        # the bridge delays by whole samples: the truth is what it does
        truth = {"stream": stream, "delay_s": round(d * fs_hz) / fs_hz}
        return {effect: {"stream": stream, "delay_s": d}}, truth
    if effect == "force_ripple":
        p = {"amplitude": _uniform(rng, s["amplitude"]), "phase_rad": _uniform(rng, s["phase_rad"]),
             "period_m": params_mod.load()["pmlsm.pole_pitch_m"]}
        return {effect: p}, dict(p)
    if effect == "stiffness_nonlinearity":
        ratio = sign * _uniform(rng, s["cubic_ratio"])
        ref = float(s["reference_rad"])
        return {effect: {"cubic_ratio": ratio, "reference_rad": ref}}, \
            {"kappa_per_rad2": ratio / ref ** 2}
    if effect == "friction":
        p = {"torque_Nm": _log_uniform(rng, s["torque_Nm_log"]),
             "smoothing_rad_s": _log_uniform(rng, s["smoothing_rad_s_log"])}
        return {effect: p}, dict(p)
    if effect == "sensor_misalignment":
        v = rng.normal(size=3)
        v *= _uniform(rng, s["angle_rad"]) / np.linalg.norm(v)
        return {effect: {"rpy_rad": v.tolist()}}, {"rpy_rad": v.tolist()}
    raise AssertionError(effect)


def _plan(cfg: dict, size: str, plant: str) -> list[tuple[str, list[str]]]:
    """(kind, effects) per case: kind "library", "inertial" or "out_of_library:NAME"
    (the out-of-library effects taken in turn)."""
    if size not in cfg["sizes"]:
        raise InputError(f"unknown benchmark size {size!r} (choose from "
                         f"{', '.join(cfg['sizes'])})")
    n = cfg["sizes"][size]
    plan = [("library", [e]) for e in EFFECT_NAMES for _ in range(n["per_effect"])]
    plan += [("library", [])] * n["none"]
    pairs = cfg["pairs"]["list"]
    plan += [("library", list(pairs[k % len(pairs)])) for k in range(n["pairs"])]
    plan += [("inertial", ["parameter_error"])] * n["inertial"]
    if plant == "mujoco":  # the native plant has no out-of-library physics
        names = cfg["out_of_library"]["effects"]
        plan += [(f"out_of_library:{names[k % len(names)]}", [UNEXPLAINED])
                 for k in range(n["out_of_library"])]
    return plan


def _fill_case(case: Case, kind: str, effects: list[str], cfg: dict, rng, fs_hz: float,
               base: params_mod.Params) -> None:
    """Draw the hidden effects of one case into it."""
    if kind.startswith("out_of_library:"):
        ool = cfg["out_of_library"]
        name = kind.split(":", 1)[1]
        p = draw_out_of_library(ool, name, rng)
        case.effects[name] = p
        case.plant_overrides = dict(ool["plant"])
        case.truth[UNEXPLAINED] = {"effect": name, "params": dict(p)}  # place: at labelling
        return
    for effect in effects:
        if effect == "parameter_error":
            case.param_change = (draw_inertial_error(cfg["parameter_draws"], rng, base)
                                 if kind == "inertial"
                                 else draw_bearing_error(cfg["strength"][effect], rng, base))
            case.truth[effect] = dict(case.param_change)
            continue
        eff, truth = _draw(effect, cfg["strength"][effect], rng, fs_hz)
        case.effects.update(eff)
        case.truth[effect] = truth


def draw_cases(cfg: dict, size: str, plant: str, seed: int | None = None,
               fs_hz: float = 1000.0) -> list[Case]:
    """The cases of one benchmark size on one plant, shuffled so that names tell nothing."""
    plan = _plan(cfg, size, check_plant(plant))
    rng = np.random.default_rng(cfg["seed"] if seed is None else seed)
    base = params_mod.load()
    cases = []
    for i, k in enumerate(rng.permutation(len(plan))):
        kind, effects = plan[k]
        case = Case(f"case_{i:03d}", int(rng.integers(1, 2**31 - 1)), label=list(effects))
        _fill_case(case, kind, effects, cfg, rng, fs_hz, base)
        cases.append(case)
    return cases


# ---- the scenario of a case ----------------------------------------------------------
def case_scenario(case: Case, scenario_name: str, plant: str, with_effects: bool = True):
    """The emulator scenario of a case on ``plant`` (its effects, or none)."""
    from twin.tower.scenario import load_scenario
    base = load_scenario(scenario_name)
    base.values["plant"]["model"] = plant
    base.values["plant"].update(case.plant_overrides)
    return base.with_effects(case.effects if with_effects else {}, seed=case.seed)


# ---- the place of an out-of-library effect -------------------------------------------
def signature_place(with_effect: np.ndarray, without: np.ndarray, noise_f: np.ndarray,
                    noise_S: np.ndarray, fs_hz: float, gap: dict) -> dict:
    """Where an effect's signature is largest, in the cells of the diagnosis's gap map
    (:func:`twin.gap.locate.gap_map`): the difference between two runs of the plant
    that differ only by the effect (same seed: the same noise), band-passed as the
    diagnosis does, its power per cabin axis (ax..gz) and fractional-octave band in
    units of the recording's noise floor on that axis. The largest cell gives the axis
    and band, and the frequency of that axis's spectral peak within the band.

    Parameters
    ----------
    with_effect, without : ndarray (n, 6)
        The cabin IMU's readings or the twin's residuals of them (ax, ay, az in m/s^2,
        gx, gy, gz in rad/s) of the two runs.
    noise_f, noise_S : ndarray
        The residual's noise floor PSD (:func:`twin.gap.spectra.noise_floor_psd`): the
        sensors' noise through the twin, not the effect.
    fs_hz : float
    gap : dict
        The gap settings: the analysis band and its bands, filter order, settle time
        and Welch length.
    """
    an = gap["analysis"]
    n = min(len(with_effect), len(without))
    bandpass = spectra.BandPass(an["f_lo_hz"], an["f_hi_hz"], fs_hz, an["filter_order"])
    diff = bandpass(with_effect[:n] - without[:n])[int(round(an["settle_s"] * fs_hz)):]
    floor_var = spectra.floor_variance(noise_f, noise_S, bandpass.sos, fs_hz)
    bands = spectra.analysis_bands(noise_f, an)
    f, S = spectra.psd(diff, fs_hz, gap["noise"]["nperseg"])
    cells = spectra.band_power(f, S, bands) / floor_var  # (nb, 6)
    b, k = np.unravel_index(int(np.argmax(cells)), cells.shape)
    lo, hi = bands[b]
    inside = (f >= lo) & (f < hi)
    return {"axis": AXES[k], "band_hz": [float(lo), float(hi)],
            "f_hz": float(f[inside][np.argmax(S[inside, k])]),
            "energy_floor_units": dict(zip(AXES, map(float, cells.sum(axis=0)),
                                           strict=True))}


def mount_mode_hz(scenario, params: params_mod.Params) -> float | None:
    """The natural frequency (Hz) of the mode of the MuJoCo plant's elastic actuator
    mount (``mount_compliance``; for ``joint_play`` the mount outside its play), from
    MuJoCo's own linearization about the equilibrium: the oscillating mode whose shape
    moves the mount's slide most relative to the other coordinates. None without one."""
    from twin.tower.mujoco_linear import F_MAX_HZ, ZETA_MAX, linearize
    from twin.tower.mujoco_model import MOUNT_EFFECTS, mount_effect
    from twin.tower.mujoco_plant import MujocoPlant
    found = mount_effect(scenario.effects)
    if found is None:
        return None
    eff = {k: found[1][k] for k in ("actuator", "f_hz", "zeta")}
    others = {k: v for k, v in scenario.effects.items() if k not in MOUNT_EFFECTS}
    plant = MujocoPlant(scenario.with_effects({**others, MOUNT_EFFECTS[0]: eff}), params)
    lin = linearize(plant)
    m = plant.model
    jid = plant._mj.mj_name2id(m, plant._mj.mjtObj.mjOBJ_JOINT, f"mount_{eff['actuator']}")
    q = int(m.jnt_qposadr[jid])
    z, v = np.linalg.eig(lin.A)
    best, best_share = None, 0.0
    for zk, vk in zip(z, v.T, strict=True):
        s = np.log(complex(zk)) / lin.h_s
        f, zeta = abs(s) / (2 * np.pi), -s.real / max(abs(s), 1e-300)
        share = abs(vk[q]) / np.linalg.norm(vk[:m.nq])
        if s.imag > 0 and f < F_MAX_HZ and zeta < ZETA_MAX and share > best_share:
            best, best_share = float(f), share
    return best
