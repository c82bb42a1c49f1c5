"""Defaults of twin.gap, read from ``config/gap.toml`` and validated (an unknown, missing
or ill-typed key is an :class:`~twin.errors.InputError` naming the key and the file)."""

from __future__ import annotations

import copy
from functools import lru_cache
from pathlib import Path

from twin.params import config_dir
from twin.tomlconfig import Integer, Kind, ListOf, Number, Text, read_toml, validate_sections

SCHEMA: dict[str, dict[str, Kind]] = {
    "analysis": {"f_lo_hz": Number(), "f_hi_hz": Number(), "filter_order": Integer(),
                 "settle_s": Number("non_negative"), "decimate": Integer(),
                 "bands_per_octave": Integer(), "max_fill_gap_s": Number("non_negative"),
                 "fit_span_s": Number(), "fit_span_ratio": Number()},
    "noise": {"white_band_lo_hz": Number(), "white_band_hi_hz": Number(), "simulate_s": Number(),
              "nperseg": Integer(), "seed": Integer(minimum=0)},
    "segments": {"standstill_speed_m_s": Number(), "min_force_N": Number(), "window_s": Number(),
                 "amplitude_ratio": Number(), "merge_gap_s": Number(), "min_segment_s": Number()},
    "steps": {"settle_s": Number(), "min_periods": Integer()},
    "ranking": {"penalty_per_param": Number(), "none_excess": Number(), "min_shrink": Number(),
                "second_excess": Number(), "max_effects": Integer(), "folds": Integer(),
                "screen": Integer(), "backfit_rounds": Integer(), "pair_screen": Integer(),
                "min_fold_gain": Number(), "clear_shrink": Number()},
    "fit": {"max_nfev": Integer(), "max_delay_s": Number(), "lag_bandwidth_lo_hz": Number(),
            "lag_bandwidth_hi_hz": Number(), "mode_f_lo_hz": Number(), "mode_f_hi_hz": Number(),
            "mode_grid_step": Number(), "friction_w_rad_s": Number(), "mode_mass_max_kg": Number(),
            "mode_refine_nfev": Integer(), "mode_grid_zetas": ListOf(Number(), min_len=1)},
    "parameter_error": {"relative": ListOf(Text()), "relative_scale": Number(),
                        "absolute_m": ListOf(Text()), "absolute_scale_m": Number(),
                        "min_gain": Number(), "min_separable": Number(), "max_params": Integer(),
                        "refine": Integer(minimum=0), "max_change_scales": Number()},
    "blackbox": {"max_poles": Integer(), "fit_rate_per_f_hi": Number(), "search_margin": Number(),
                 "grid_step_rel": Number(), "grid_zetas": ListOf(Number(), min_len=1),
                 "grid_stride": Integer(), "zeta_min": Number(), "zeta_max": Number(),
                 "fold_chunk_s": Number(), "min_record_s": Number(), "min_explained": Number(),
                 "order_gain": Number(), "max_nfev": Integer(), "also_axis_share": Number(),
                 "min_pole_share": Number(), "light_zeta": Number(), "heavy_zeta": Number()},
    "report": {"where_cells": Integer(), "signal_points": Integer(), "signal_window_s": Number()},
}


def default_path() -> Path:
    return config_dir() / "gap.toml"


def load_settings(path: str | Path | None = None) -> dict:
    """``{section: {key: value}}`` of a gap settings file (a fresh copy)."""
    return copy.deepcopy(_load(str(path or default_path())))


@lru_cache(maxsize=4)
def _load(path: str) -> dict:
    return validate_sections(read_toml(path), SCHEMA, path)
