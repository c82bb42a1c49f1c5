"""Ride comfort as a lift engineer's meter computes it (no server, no bus).

ISO 2631-1 / ISO 8041-1 weightings (:mod:`.weighting`), ISO 18738-1 vibration
(:mod:`.vibration`) and motion (:mod:`.motion`), VDI 2057 perception (:mod:`.vdi2057`),
readers (:mod:`.sources`), the whole analysis (:mod:`.report`).
"""

from twin.comfort.config import load_config
from twin.comfort.motion import Boundaries, Motion, MotionAnalysis, analyse_motion
from twin.comfort.report import ComfortReport, analyse
from twin.comfort.sources import CabinSignals, read_cabin, read_evimp1, read_interchange, read_plain
from twin.comfort.vdi2057 import perception, perception_band, weighted_rms
from twin.comfort.vibration import a95, half_cycle_peaks, peak_to_peak, vibration
from twin.comfort.weighting import WD, WK, analog_response, design_filter, weight

__all__ = [
    "WD", "WK", "Boundaries", "CabinSignals", "ComfortReport", "Motion", "MotionAnalysis",
    "a95", "analog_response", "analyse", "analyse_motion", "design_filter", "half_cycle_peaks",
    "load_config", "peak_to_peak", "perception", "perception_band", "read_cabin",
    "read_evimp1", "read_interchange", "read_plain", "vibration", "weight", "weighted_rms",
]
