import numpy as np
import pytest

from twin.comfort.config import load_config
from twin.comfort.motion import analyse_motion


def ride(fs=1000.0, jerk=1.0, a_max=1.0, cruise_s=6.0, rest_s=3.0, sign=1.0, noise=0.0):
    """Jerk-limited ride: ramps of `jerk`, plateaus of a_max 1 s, cruise, then mirror."""
    ramp = a_max / jerk
    seg = [(rest_s, 0), (ramp, jerk), (1.0, 0), (ramp, -jerk), (cruise_s, 0),
           (ramp, -jerk), (1.0, 0), (ramp, jerk), (rest_s, 0)]
    j = np.concatenate([np.full(int(round(d * fs)), v) for d, v in seg])
    a = np.cumsum(j) / fs
    rng = np.random.default_rng(0)
    return sign * a + noise * rng.standard_normal(a.size), fs


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_jerk_ramp_of_1_gives_1(sign):
    a, fs = ride(sign=sign)
    m = analyse_motion(a, fs, load_config()["motion"])
    assert m.motion.direction == int(sign)
    assert m.motion.max_jerk_mps3 == pytest.approx(1.0, rel=0.01)
    assert m.motion.max_acceleration_mps2 == pytest.approx(1.0, rel=0.01)
    assert m.motion.max_deceleration_mps2 == pytest.approx(1.0, rel=0.01)
    assert m.motion.a95_acceleration_mps2 == pytest.approx(1.0, rel=0.01)
    # v_max = a*(ramp + plateau) = 2 m/s; distance by hand: each accel phase 0.5*2*3=3 m ..
    assert m.motion.max_velocity_mps == pytest.approx(2.0, rel=0.01)
    assert m.motion.v95_mps == pytest.approx(2.0, rel=0.01)
    # accel phase 3 s symmetric about v=1: 3 m; cruise 6 s * 2 m/s: 12 m; decel 3 m
    assert m.motion.travel_distance_m == pytest.approx(18.0, rel=0.01)
    b = m.boundaries
    assert b.travel_start_s == pytest.approx(3.0, abs=0.02)
    assert b.travel_stop_s == pytest.approx(3.0 + 12.0, abs=0.02)
    assert b.ride_start_s == pytest.approx(b.travel_start_s - 0.5)
    assert b.ride_stop_s == pytest.approx(b.travel_stop_s + 0.5)
    # 0.5 m after start: s = t^3/6 up to 1 s (1/6 m), then 1/6 + tau/2 + tau^2/2 = 0.5
    tau = (-1 + np.sqrt(1 + 8 / 3)) / 2
    assert b.inner_start_s - b.travel_start_s == pytest.approx(1 + tau, abs=0.02)


def test_no_travel_returns_none():
    rng = np.random.default_rng(1)
    assert analyse_motion(0.01 * rng.standard_normal(5000), 500.0,
                          load_config()["motion"]) is None


def test_cumulative_trapezoid_matches_scipy_bit_for_bit():
    from scipy import integrate

    from twin.comfort.motion import cumulative_trapezoid
    y = np.random.default_rng(2).standard_normal(1001)
    ref = integrate.cumulative_trapezoid(y, dx=1e-3, initial=0.0)
    assert np.array_equal(cumulative_trapezoid(y, 1e-3), ref)
    assert cumulative_trapezoid(np.zeros(0), 1e-3).size == 0


@pytest.mark.parametrize("window_s", [(0.0, 4.0), (3.5, 9.5)])
def test_a_window_that_cuts_the_ride_is_vibration_only(window_s):
    """A live window (or a file) that starts during the cruise has no acceleration
    phase: the report says so and rates vibration, never an IndexError (a 500)."""
    from twin.comfort.report import analyse
    from twin.comfort.sources import CabinSignals
    from twin.errors import InputError
    az, fs = ride()  # rest 3 s, accelerate 3 s, cruise 6 s, decelerate, rest
    part = az[int(window_s[0] * fs):int(window_s[1] * fs)]  # ends in acceleration / cruise
    sig = CabinSignals(np.zeros_like(part), np.zeros_like(part), part, fs, 0.0, "cut", "csv")
    report = analyse(sig, load_config())
    assert report.motion is None and "cuts the ride" in report.motion_note
    assert report.axes["z"].window == "record" and report.to_dict()["motion"] is None
    with pytest.raises(InputError, match="cuts the ride"):
        analyse(sig, load_config(), motion="require")
