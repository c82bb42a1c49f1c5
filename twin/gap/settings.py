"""Defaults of twin.gap, read from ``config/gap.toml`` and validated (an unknown, missing
or ill-typed key is an :class:`~twin.errors.InputError` naming the key and the file)."""

from __future__ import annotations

import copy
from functools import lru_cache
from pathlib import Path

from twin.params import config_dir
from twin.tomlconfig import read_toml, validate_sections

SCHEMA: dict[str, dict[str, type]] = {
    "analysis": {"f_lo_hz": float, "f_hi_hz": float, "filter_order": int, "settle_s": float,
                 "decimate": int, "bands_per_octave": int, "max_fill_gap_s": float,
                 "fit_span_s": float, "fit_span_ratio": float},
    "noise": {"white_band_lo_hz": float, "white_band_hi_hz": float, "simulate_s": float,
              "nperseg": int, "seed": int},
    "segments": {"standstill_speed_m_s": float, "min_force_N": float, "window_s": float,
                 "amplitude_ratio": float, "merge_gap_s": float, "min_segment_s": float},
    "steps": {"settle_s": float, "min_periods": int},
    "ranking": {"penalty_per_param": float, "none_excess": float, "min_shrink": float,
                "second_excess": float, "max_effects": int, "folds": int, "screen": int,
                "backfit_rounds": int, "pair_screen": int, "min_fold_gain": float,
                "clear_shrink": float},
    "fit": {"max_nfev": int, "max_delay_s": float, "lag_bandwidth_lo_hz": float,
            "lag_bandwidth_hi_hz": float, "mode_f_lo_hz": float, "mode_f_hi_hz": float,
            "mode_grid_step": float, "friction_w_rad_s": float,
            "mode_mass_max_kg": float, "mode_refine_nfev": int, "mode_grid_zetas": list},
    "parameter_error": {"relative": list, "relative_scale": float, "absolute_m": list,
                        "absolute_scale_m": float, "min_gain": float,
                        "min_separable": float, "max_params": int, "refine": int,
                        "max_change_scales": float},
    "blackbox": {"max_poles": int, "fit_rate_per_f_hi": float, "search_margin": float,
                 "grid_step_rel": float, "grid_zetas": list, "grid_stride": int,
                 "zeta_min": float, "zeta_max": float, "fold_chunk_s": float,
                 "min_record_s": float, "min_explained": float, "order_gain": float,
                 "max_nfev": int, "also_axis_share": float, "min_pole_share": float,
                 "light_zeta": float, "heavy_zeta": float},
    "report": {"where_cells": int, "signal_points": int, "signal_window_s": float},
}
NON_NEGATIVE = frozenset({("noise", "seed"), ("analysis", "settle_s"),
                          ("analysis", "max_fill_gap_s"),
                          ("parameter_error", "refine")})


def default_path() -> Path:
    return config_dir() / "gap.toml"


def load_settings(path: str | Path | None = None) -> dict:
    """``{section: {key: value}}`` of a gap settings file (a fresh copy)."""
    return copy.deepcopy(_load(str(path or default_path())))


@lru_cache(maxsize=4)
def _load(path: str) -> dict:
    return validate_sections(read_toml(path), SCHEMA, path, NON_NEGATIVE)
