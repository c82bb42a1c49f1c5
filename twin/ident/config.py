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
from twin.tomlconfig import AnyOf, Choice, Integer, Kind, Number, read_toml, validate_sections

SCHEMA: dict[str, dict[str, Kind]] = {
    "plan": {"f_start_hz": Number(), "f_stop_hz": Number(), "f_step_hz": Number(),
             "amplitude_N": Number(), "actuator": Choice(("1", "2", "both")),
             "settle_time_constants": Number(), "min_periods": Integer(), "min_window_s": Number(),
             "guard_periods": Integer(minimum=0), "ramp_s": Number("non_negative"),
             "fs_hz": Number()},
    "detect": {"min_force_N": Number(), "hysteresis": Number(), "period_rtol": Number(),
               "amplitude_rtol": Number(), "other_actuator_max_ratio": Number(),
               "idle_fundamental_max_ratio": Number(), "idle_input_significance": Number(),
               "settle_s": AnyOf((Number("non_negative"), Choice(("auto",)))),
               "min_window_s": Number(), "window_s": Number(), "window_periods": Integer(),
               "guard_periods": Integer(minimum=0), "min_periods": Integer(),
               "experiment_pause_s": Number(), "experiment_amplitude_rtol": Number()},
    "noise": {"imu_rms_mps2": Number("non_negative"), "force_rms_N": Number("non_negative"),
              "seed": Integer(minimum=0)},
    "fit": {"ci_level": Number(), "constraint_weight": Number("non_negative"),
            "peak_search_rel": Number(), "chi2_quantile": Number(), "warn_rel_ci": Number(),
            "warn_correlation": Number(), "max_nfev": Integer(),
            "tied_form": Choice(("sqrt", "zeta")), "stderr_floor_rel": Number(),
            "relinearize": Integer(minimum=0), "linearity_significance": Number(),
            "linearity_f_rtol": Number(), "clock_rate_ppm": Number("non_negative")},
    "synth": {"oversample": Integer()},
    "adopt": {"max_chi2_per_dof": Number(), "max_ci_half_width_rel": Number()},
}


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
    out = validate_sections(raw, SCHEMA, where)
    if not 0 < out["fit"]["ci_level"] < 1 or not 0 < out["fit"]["chi2_quantile"] < 1:
        raise InputError(f"{where}: keys 'fit.ci_level' and 'fit.chi2_quantile' must lie "
                         "in (0, 1)")
    if out["plan"]["f_stop_hz"] < out["plan"]["f_start_hz"]:
        raise InputError(f"{where}: key 'plan.f_stop_hz' is below 'plan.f_start_hz'")
    return copy.deepcopy(out)
