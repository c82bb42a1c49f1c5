"""Defaults of twin.comfort, read from ``config/comfort.toml`` and validated.

The file holds every numeric default (boundaries, filters, bands); this module only
knows which keys exist and of which type, so a typo or a wrong type in the file is an
:class:`~twin.errors.InputError` naming the key and the file, not a silent default.
"""

from __future__ import annotations

import copy
from functools import lru_cache
from pathlib import Path

from twin.errors import InputError
from twin.resources import config_dir
from twin.tomlconfig import Integer, Kind, Number, Text, read_toml, validate_sections


def default_path() -> Path:
    """``comfort.toml`` of the configuration folder (:func:`twin.resources.config_dir`)."""
    return config_dir() / "comfort.toml"


WINDOWS = ("ride", "inner", "constant_velocity", "record")

# section -> key -> expected type; float keys accept integers too.
SCHEMA: dict[str, dict[str, Kind]] = {
    "input": {"standard_gravity_mps2": Number(), "min_samples": Integer(),
              "time_step_rtol": Number()},
    "weighting": {"accuracy_band_hz": Number(), "max_deviation_db": Number(),
                  "min_internal_rate_hz": Number(), "interpolation_attenuation_db": Number(),
                  "startup_decay_fraction": Number()},
    "vibration": {"peak_interpolation_half_taps": Integer(),
                  "peak_interpolation_kaiser_beta": Number(), "window_x": Text(),
                  "window_y": Text(), "window_z": Text()},
    "motion": {"lowpass_hz": Number(), "lowpass_order": Integer(), "detection_lowpass_hz": Number(),
               "detection_lowpass_order": Integer(), "detection_threshold_mps2": Number(),
               "rest_band_mps2": Number(), "min_travel_m": Number(), "start_margin_s": Number(),
               "distance_margin_m": Number(), "constant_acceleration_fraction": Number(),
               "constant_velocity_fraction": Number()},
    "vdi2057": {"perception_threshold_mps2": Number(), "barely_perceptible_low_mps2": Number(),
                "barely_perceptible_high_mps2": Number(), "rule_of_thumb_a95_per_rms": Number(),
                "rule_of_thumb_pkpk_per_rms": Number()},
}


def load_config(path: str | Path | None = None) -> dict:
    """Read and validate a comfort configuration file.

    Parameters
    ----------
    path : str or Path, optional
        The TOML file; :func:`default_path` when omitted.

    Returns
    -------
    dict
        ``{section: {key: value}}`` with every key of :data:`SCHEMA` present; a fresh
        copy, so callers may override values.
    """
    path = Path(path) if path is not None else default_path()
    return copy.deepcopy(_load_cached(str(path)))


@lru_cache(maxsize=8)
def _load_cached(path: str) -> dict:
    return validate_config(read_toml(path), path)


def validate_config(raw: dict, where: str) -> dict:
    """Check sections, keys, types and ranges; return the validated dict."""
    out = validate_sections(raw, SCHEMA, where)
    for axis in "xyz":
        name = out["vibration"][f"window_{axis}"]
        if name not in WINDOWS:
            raise InputError(f"{where}: key 'vibration.window_{axis}' = {name!r}, "
                             f"expected one of {', '.join(WINDOWS)}")
    return out
