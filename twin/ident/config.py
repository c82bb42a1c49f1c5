"""Defaults of twin.ident, read from ``config/ident.toml`` and validated.

The file holds every numeric default (plan, detection, noise, fit); this module only
knows the keys and their types, so a typo is an :class:`~twin.errors.InputError` naming
the key and the file, never a silent default.
"""

from __future__ import annotations

import copy
from pathlib import Path

from twin import params as params_mod
from twin.errors import InputError
from twin.tomlconfig import read_toml, validate_sections

SCHEMA: dict[str, dict[str, type]] = {
    "plan": {"f_start_hz": float, "f_stop_hz": float, "f_step_hz": float,
             "amplitude_N": float, "actuator": str, "settle_time_constants": float,
             "min_periods": int, "min_window_s": float, "guard_periods": int,
             "ramp_s": float, "fs_hz": float},
    "detect": {"min_force_N": float, "hysteresis": float, "period_rtol": float,
               "amplitude_rtol": float, "other_actuator_max_ratio": float,
               "idle_fundamental_max_ratio": float, "idle_input_significance": float,
               "settle_s": object,
               "min_window_s": float, "window_s": float, "window_periods": int,
               "guard_periods": int, "min_periods": int,
               "experiment_pause_s": float, "experiment_amplitude_rtol": float},
    "noise": {"imu_rms_mps2": float, "force_rms_N": float, "seed": int},
    "fit": {"ci_level": float, "constraint_weight": float, "peak_search_rel": float,
            "chi2_quantile": float, "warn_rel_ci": float, "warn_correlation": float,
            "max_nfev": int, "tied_form": str, "stderr_floor_rel": float,
            "relinearize": int, "linearity_significance": float,
            "linearity_f_rtol": float, "clock_rate_ppm": float},
    "synth": {"oversample": int},
    "adopt": {"max_chi2_per_dof": float, "max_ci_half_width_rel": float},
}
NONNEGATIVE = {("plan", "guard_periods"), ("detect", "guard_periods"),
               ("noise", "imu_rms_mps2"), ("noise", "force_rms_N"), ("noise", "seed"),
               ("plan", "ramp_s"), ("fit", "constraint_weight"), ("fit", "relinearize"),
               ("fit", "clock_rate_ppm")}
TIED_FORMS = ("sqrt", "zeta")
ACTUATOR_CHOICES = ("1", "2", "both")


def default_path() -> Path:
    return params_mod.config_dir() / "ident.toml"


def load_config(path: str | Path | None = None) -> dict:
    """Read and validate an identification configuration.

    Returns
    -------
    dict
        ``{section: {key: value}}`` with every key of :data:`SCHEMA`, a fresh copy.
    """
    path = Path(path) if path is not None else default_path()
    return validate_config(read_toml(path), str(path))


def validate_config(raw: dict, where: str) -> dict:
    """Check sections, keys, types and signs; return a validated copy."""
    out = validate_sections(raw, SCHEMA, where, frozenset(NONNEGATIVE))
    if out["fit"]["tied_form"] not in TIED_FORMS:
        raise InputError(f"{where}: key 'fit.tied_form': {out['fit']['tied_form']!r}, "
                         f"expected one of {', '.join(TIED_FORMS)}")
    if out["plan"]["actuator"] not in ACTUATOR_CHOICES:
        raise InputError(f"{where}: key 'plan.actuator': {out['plan']['actuator']!r}, "
                         f"expected one of {', '.join(ACTUATOR_CHOICES)}")
    if not 0 < out["fit"]["ci_level"] < 1 or not 0 < out["fit"]["chi2_quantile"] < 1:
        raise InputError(f"{where}: keys 'fit.ci_level' and 'fit.chi2_quantile' must lie "
                         "in (0, 1)")
    settle = out["detect"]["settle_s"]  # seconds (>= 0) or "auto" (twin.ident.steps)
    if settle != "auto":
        if isinstance(settle, bool) or not isinstance(settle, (int, float)) or settle < 0:
            raise InputError(f"{where}: key 'detect.settle_s' = {settle!r}: expected a "
                             "number of seconds >= 0 or \"auto\"")
        out["detect"]["settle_s"] = float(settle)
    if out["plan"]["f_stop_hz"] < out["plan"]["f_start_hz"]:
        raise InputError(f"{where}: key 'plan.f_stop_hz' is below 'plan.f_start_hz'")
    return copy.deepcopy(out)
