"""The physical range of every candidate's parameters: what a tower can have.

A fitted effect is only an explanation when its parameters could exist: a delay is not
negative, a damping ratio lies in (0, 1), a lag's corner and a mode's frequency lie in
the band the recording measures, a friction torque is positive, a re-fitted mass,
stiffness or inertia stays positive. The diagnosis refuses an effect outside its range
(a second effect of -0.23 ms is a fit of noise, not a finding), and the blind benchmark
counts any reported one.
"""

from __future__ import annotations

import numpy as np


def _band(settings: dict) -> tuple[float, float]:
    an = settings["analysis"]
    return an["f_lo_hz"], an["f_hi_hz"]


def _structural_mode(p: dict, settings: dict) -> list[str]:
    lo, hi = _band(settings)
    out = []
    if not lo <= p["f_hz"] <= hi:
        out.append(f"f_hz {p['f_hz']:.4g} outside the measured band {lo:g}-{hi:g} Hz")
    if not 0.0 < p["zeta"] < 1.0:
        out.append(f"zeta {p['zeta']:.4g} not in (0, 1)")
    m, m_max = p.get("mass_kg", 0.0), settings["fit"]["mode_mass_max_kg"]
    if not 0.0 <= m < 0.999 * m_max:
        out.append(f"mass_kg {m:.4g} outside [0, {m_max:g}) kg: at the search's bound, the "
                   "mode stands in for something else")
    return out


def _actuator_lag(p: dict, settings: dict) -> list[str]:
    lo, hi = _band(settings)
    b = p["bandwidth_hz"]
    return [] if lo <= b <= hi else [
        f"bandwidth_hz {b:.4g}: the corner lies outside the measured band {lo:g}-{hi:g} Hz"]


def _delay(p: dict, settings: dict) -> list[str]:
    d, span = p["delay_s"], settings["fit"]["max_delay_s"]
    if d < 0.0:
        return [f"delay_s {d:.3g}: a stream cannot be read before it is measured"]
    return [] if d <= span else [f"delay_s {d:.3g} beyond the {span:g} s searched"]


def _force_ripple(p: dict, settings: dict) -> list[str]:
    a = p["amplitude"]
    return [] if 0.0 <= a < 1.0 else [f"amplitude {a:.3g} not in [0, 1)"]


def _stiffness_nonlinearity(p: dict, settings: dict) -> list[str]:
    r = p["cubic_ratio_at_1mrad"]
    # a softening spring keeps a positive tangent stiffness 1 + 3 r at 1 mrad, the
    # bearing's range of motion
    return [] if np.isfinite(r) and 1.0 + 3.0 * r > 0.0 else [
        f"cubic ratio {r:.3g} at 1 mrad: the bearing's tangent stiffness is not positive"]


def _friction(p: dict, settings: dict) -> list[str]:
    out = []
    if not p["torque_Nm"] > 0.0:
        out.append(f"torque_Nm {p['torque_Nm']:.3g} not positive")
    if not p["smoothing_rad_s"] > 0.0:
        out.append(f"smoothing_rad_s {p['smoothing_rad_s']:.3g} not positive")
    return out


def _sensor_misalignment(p: dict, settings: dict) -> list[str]:
    a = np.abs(np.asarray(p["rpy_rad"], float))
    return [] if np.all(a < np.pi / 4) else [f"rotation {np.degrees(a.max()):.1f} deg "
                                              "is a mounting error, not a misalignment"]


def _parameter_error(p: dict, settings: dict) -> list[str]:
    out = []
    for key, ch in p.get("changes", {}).items():
        positive = "mass" in key or "inertia" in key or key.startswith("bearing.")
        if positive and not ch["fitted"] > 0.0:
            out.append(f"{key} re-fitted to {ch['fitted']:.4g}: must be positive")
    for name in ("c_Nm_per_rad", "d_Nms_per_rad"):
        if name in p and min(p[name]) <= 0.0:
            out.append(f"bearing {name} re-fitted to {min(p[name]):.4g}: must be positive")
    return out


RANGES = {"structural_mode": _structural_mode, "actuator_lag": _actuator_lag,
          "delay": _delay, "force_ripple": _force_ripple,
          "stiffness_nonlinearity": _stiffness_nonlinearity, "friction": _friction,
          "sensor_misalignment": _sensor_misalignment, "parameter_error": _parameter_error}


def out_of_range(effect: str, params: dict, settings: dict) -> list[str]:
    """What lies outside the physical range in a fitted effect's parameters (empty when
    every one is inside).

    Parameters
    ----------
    effect : str
        A candidate's name (:data:`twin.gap.effects.EFFECT_NAMES`).
    params : dict
        Its fitted parameters as the diagnosis reports them (``found_params[effect]``).
    settings : dict
        The gap settings (:func:`twin.gap.settings.load_settings`): the analysis band
        and the delay span.
    """
    return RANGES[effect](params, settings)
