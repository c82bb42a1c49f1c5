"""VDI 2057 / ISO 2631-1 weighted RMS and the perception bands the paper cites.

The paper (section 2) places the perception threshold at 0.015 m/s^2 and the "barely
perceptible" band at 0.02 to 0.8 m/s^2 (weighted RMS), and converts RMS to A95 with a
factor of 4 and to peak-to-peak with a factor of 8. Those factors are rules of thumb
for typical lift vibration, not part of any standard: they are reported as estimates
beside the measured ISO 18738-1 values, never instead of them.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class Perception:
    """Weighted RMS (m/s^2) of one axis, its band and the rule-of-thumb estimates."""

    rms_w: float
    band: str
    rule_of_thumb_a95_pkpk: float
    rule_of_thumb_max_pkpk: float

    def to_dict(self) -> dict:
        return asdict(self)


def weighted_rms(weighted) -> float:
    """Root mean square of a weighted acceleration (ISO 2631-1 clause 6.1), m/s^2."""
    x = np.asarray(weighted, dtype=float)
    return float(np.sqrt(np.mean(x * x))) if x.size else float("nan")


def perception_band(rms_w: float, config: dict) -> str:
    """Band of a weighted RMS value after the paper's VDI 2057 figures.

    Returns one of ``"below perception threshold"``, ``"perceptible"`` (threshold up to
    the barely-perceptible band), ``"barely perceptible"``, ``"above barely
    perceptible"``.
    """
    c = config
    if not rms_w >= c["perception_threshold_mps2"]:
        return "below perception threshold"
    if rms_w < c["barely_perceptible_low_mps2"]:
        return "perceptible"
    if rms_w <= c["barely_perceptible_high_mps2"]:
        return "barely perceptible"
    return "above barely perceptible"


def perception(weighted, config: dict) -> Perception:
    """Weighted RMS, band and rule-of-thumb A95 / peak-to-peak of a weighted signal.

    Parameters
    ----------
    weighted : array_like
        Weighted acceleration within the evaluation window (m/s^2).
    config : dict
        The ``[vdi2057]`` table of ``config/comfort.toml``.
    """
    rms = weighted_rms(weighted)
    return Perception(rms, perception_band(rms, config),
                      config["rule_of_thumb_a95_per_rms"] * rms,
                      config["rule_of_thumb_pkpk_per_rms"] * rms)
