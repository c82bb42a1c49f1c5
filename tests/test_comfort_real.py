"""The real EVA-625 export: parses, and the analysis is physically plausible."""

from pathlib import Path

import numpy as np
import pytest

from twin.comfort import analyse, load_config, read_cabin

# a copy of ../shared/data/eva625/2024F1447R01.txt (a real EVA-625 export)
EVA = Path(__file__).parent / "data" / "eva625" / "2024F1447R01.txt"


def test_real_eva625_ride():
    cfg = load_config()
    s = read_cabin(EVA, cfg["input"])
    assert s.format == "evimp1" and s.fs_hz == 256.0
    assert s.n == len(EVA.read_text().splitlines()) - 2  # one row per sample
    r = analyse(s, cfg, motion="require")
    m, b = r.motion.motion, r.motion.boundaries
    assert 0 < b.travel_start_s < b.travel_stop_s < r.duration_s
    # independent check of the distance: integrate z twice without the module's filtering
    az = s.az - s.az[: int(b.travel_start_s * s.fs_hz)].mean()
    v = np.cumsum(az) / s.fs_hz
    d = np.cumsum(v) / s.fs_hz
    assert m.travel_distance_m == pytest.approx(abs(d[int(b.travel_stop_s * s.fs_hz)]), rel=0.05)
    # passenger lift: ~0.3..1.5 m/s^2, 0.5..10 m/s
    assert 0.2 < m.max_acceleration_mps2 < 1.5 and 0.2 < m.max_deceleration_mps2 < 1.5
    assert m.a95_acceleration_mps2 <= m.max_acceleration_mps2
    assert 0.5 < m.max_velocity_mps < 10 and m.v95_mps <= m.max_velocity_mps
    # cross-check speed with distance / time (trapezoidal profile: between d/T and 2 d/T)
    assert m.travel_distance_m / m.travel_time_s < m.max_velocity_mps
    assert m.max_velocity_mps < 2 * m.travel_distance_m / m.travel_time_s
    for axis in "xyz":
        a = r.axes[axis].vibration
        assert 0 < a.a95_pkpk <= a.max_pkpk < 1.0  # a lift, not a shaker
