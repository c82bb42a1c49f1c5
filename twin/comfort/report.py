"""The whole comfort analysis of one recording, as one :class:`ComfortReport`."""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from twin.comfort.motion import MotionAnalysis, PartialTravel, analyse_motion
from twin.comfort.sources import CabinSignals
from twin.comfort.vdi2057 import Perception, perception
from twin.comfort.vibration import VibrationResult, vibration
from twin.comfort.weighting import design_filter
from twin.errors import InputError

AXES = ("x", "y", "z")
AXIS_WEIGHTING = {"x": "Wd", "y": "Wd", "z": "Wk"}
MOTION_MODES = ("auto", "require", "off")


@dataclass
class AxisReport:
    """Vibration (ISO 18738-1) and weighted RMS (VDI 2057) of one axis."""

    weighting: str
    window: str
    window_s: tuple[float, float]
    vibration: VibrationResult
    perception: Perception

    def to_dict(self) -> dict:
        v, p = self.vibration, self.perception
        return {"max_pkpk": _num(v.max_pkpk), "a95_pkpk": _num(v.a95_pkpk),
                "rms_w": _num(p.rms_w), "n_pkpk": v.n_pkpk, "t_max_pkpk_s": _num(v.t_max_s),
                "weighting": self.weighting, "window": self.window,
                "window_s": [_num(self.window_s[0]), _num(self.window_s[1])],
                "vdi2057_band": p.band,
                "rule_of_thumb": {"a95_pkpk_from_rms_x4": _num(p.rule_of_thumb_a95_pkpk),
                                  "pkpk_from_rms_x8": _num(p.rule_of_thumb_max_pkpk)}}


@dataclass
class ComfortReport:
    """Result of :func:`analyse`. Units: m/s^2, m/s, m/s^3, m, s."""

    source: str
    format: str
    fs_hz: float
    duration_s: float
    axes: dict[str, AxisReport]
    motion: MotionAnalysis | None
    motion_note: str
    resampled: bool = False
    weighted: dict[str, np.ndarray] = field(default_factory=dict, repr=False)
    t0_s: float = 0.0

    def to_dict(self) -> dict:
        """The JSON object of ``twin comfort --json``."""
        out = {a: self.axes[a].to_dict() for a in AXES}
        out["motion"] = ({k: _num(v) for k, v in self.motion.motion.to_dict().items()}
                         if self.motion else None)
        out["boundaries"] = ({k: _num(v) for k, v in self.motion.boundaries.to_dict().items()}
                             if self.motion else
                             {"record_start_s": self.t0_s,
                              "record_stop_s": self.t0_s + self.duration_s})
        out.update(fs_hz=self.fs_hz, duration_s=self.duration_s, source=self.source,
                   format=self.format, resampled=self.resampled, motion_note=self.motion_note,
                   units={"acceleration": "m/s^2", "velocity": "m/s", "jerk": "m/s^3",
                          "distance": "m", "time": "s"})
        return out


def _num(v):
    """JSON-safe number: NaN and None become None."""
    if v is None:
        return None
    if isinstance(v, (int, np.integer)) and not isinstance(v, bool):
        return int(v)
    v = float(v)
    return v if np.isfinite(v) else None


def analyse(signals: CabinSignals, config: dict, motion: str = "auto") -> ComfortReport:
    """Weight, evaluate vibration per axis, and (if there is travel) the motion.

    Parameters
    ----------
    signals : CabinSignals
        From :mod:`twin.comfort.sources`.
    config : dict
        The whole validated ``config/comfort.toml``.
    motion : {"auto", "require", "off"}
        "auto": motion values when travel is detected, else a vibration-only report over
        the whole record; "require": no travel is an :class:`InputError`; "off": never.

    Returns
    -------
    ComfortReport
    """
    if motion not in MOTION_MODES:
        raise InputError(f"unknown motion mode {motion!r} (use {', '.join(MOTION_MODES)})")
    if signals.n < config["input"]["min_samples"]:
        raise InputError(f"{signals.source}: {signals.n} sample(s), need at least "
                         f"{config['input']['min_samples']}")
    # The weightings (sosfilt releases the GIL) run in threads while this thread does the
    # motion analysis; then each axis's vibration is evaluated in its own thread.
    with ThreadPoolExecutor(max_workers=3) as pool:
        pending = _weight_axes(signals, config, pool)
        found, note = _motion(signals, config, motion)
        weighted = {a: f.result() for a, f in pending.items()}
        futures = {a: pool.submit(_axis_report, a, weighted[a], found, signals, config)
                   for a in AXES}
        axes = {a: f.result() for a, f in futures.items()}
    return ComfortReport(signals.source, signals.format, signals.fs_hz, signals.duration_s,
                         axes, found, note, signals.resampled, weighted, signals.t0_s)


def _motion(signals: CabinSignals, config: dict, motion: str
            ) -> tuple[MotionAnalysis | None, str]:
    """Motion analysis of z as asked by ``motion``, and the report's note about it."""
    if motion == "off":
        return None, "motion not asked (--motion off)"
    try:
        found = analyse_motion(signals.az, signals.fs_hz, config["motion"], signals.t0_s)
    except PartialTravel as exc:
        if motion == "require":
            raise InputError(f"{signals.source}: {exc}; motion values need a whole ride "
                             "(use --motion auto for vibration only)") from None
        return None, f"{exc}: vibration over the whole record"
    if found is not None:
        return found, "travel detected"
    note = ("no travel detected (z never leaves its rest level by "
            f"{config['motion']['detection_threshold_mps2']:g} m/s^2 over at least "
            f"{config['motion']['min_travel_m']:g} m): vibration over the whole record")
    if motion == "require":
        raise InputError(f"{signals.source}: no travel detected: {note.split(': ')[0]}"
                         f"; motion values need a ride (use --motion auto for "
                         "vibration only)")
    return None, note


def _axis_report(axis: str, w: np.ndarray, found: MotionAnalysis | None,
                 signals: CabinSignals, config: dict) -> AxisReport:
    """Vibration and perception of one weighted axis within its evaluation window."""
    vib = config["vibration"]
    fs = signals.fs_hz
    window = vib[f"window_{axis}"] if found else "record"
    (t_a, t_b), window = _window_s(window, found, signals)
    if window != "record":
        # the weighting's start-up stays out of a window found from the travel (a record
        # window starts with the record: the filter starts steady for its first sample)
        t_a = max(t_a, signals.t0_s + _filter(axis, signals, config).startup_s(
            config["weighting"]["startup_decay_fraction"]))
    i0 = max(0, int(np.ceil((t_a - signals.t0_s) * fs - 1e-9)))
    i1 = min(signals.n, int(np.floor((t_b - signals.t0_s) * fs + 1e-9)) + 1)
    v = vibration(w, fs, i0, i1, signals.t0_s, True, vib["peak_interpolation_half_taps"],
                  vib["peak_interpolation_kaiser_beta"])
    return AxisReport(AXIS_WEIGHTING[axis], window, (t_a, t_b), v,
                      perception(w[i0:i1], config["vdi2057"]))


def _weight_axes(signals: CabinSignals, config: dict, pool: ThreadPoolExecutor
                 ) -> dict[str, Future]:
    """Start weighting x, y, z in ``pool``; the futures give the weighted signals."""
    data = {"x": signals.ax, "y": signals.ay, "z": signals.az}
    return {a: pool.submit(_filter(a, signals, config).apply_steady, data[a]) for a in AXES}


def _filter(axis: str, signals: CabinSignals, config: dict):
    """The weighting filter of ``axis`` at the signals' rate (designs are cached)."""
    return design_filter(AXIS_WEIGHTING[axis], signals.fs_hz, config["weighting"])


def _window_s(name: str, found: MotionAnalysis | None, signals: CabinSignals):
    """Start and stop time of an evaluation window, and its (possibly fallen-back) name."""
    record = (signals.t0_s, signals.t0_s + (signals.n - 1) / signals.fs_hz)
    if found is None or name == "record":
        return record, "record"
    b = found.boundaries
    if name == "inner" and b.inner_start_s is not None:
        return (b.inner_start_s, b.inner_stop_s), name
    if name == "constant_velocity":
        return (b.constant_velocity_start_s, b.constant_velocity_stop_s), name
    # "ride", and "inner" on a travel too short for the distance margins
    return (b.ride_start_s, b.ride_stop_s), "ride"
