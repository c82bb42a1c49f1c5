"""Ride boundaries on a vibrating car, and the weighting's start-up kept out of the windows.

The ride is built from physics: a jerk-limited trip (jerk 1 m/s^3, 0.8 m/s^2, 1.6 m/s)
with 4 s at rest on both sides, sampled at 256 Hz like the EVA-625; on z 0.1 m/s^2 of
8 Hz over the whole record (a car vibrating at standstill above the 0.05 m/s^2
detection threshold); on x a tilt offset of 0.2 m/s^2 (the weighting's high-pass
answers its start with a transient), 5 Hz building vibration, a sway during travel and
sensor noise.
"""

import numpy as np
import pytest

from twin.comfort import analyse, load_config
from twin.comfort.motion import analyse_motion
from twin.comfort.sources import CabinSignals
from twin.comfort.weighting import design_filter

FS = 256.0
JERK, ACC, SPEED, REST_S, CRUISE_S = 1.0, 0.8, 1.6, 4.0, 5.0
VIB_MPS2, VIB_HZ = 0.1, 8.0
# The boundaries are refined on the 10 Hz signal, trip plus vibration: it is last (first)
# back at rest within the time the acceleration ramp takes to outgrow the vibration,
# VIB / JERK = 0.1 s; plus one sample.
TOLERANCE_S = VIB_MPS2 / JERK + 1 / FS


def _trip(rest_s=REST_S):
    """Time, acceleration, speed, and the true travel start and stop."""
    ramp = ACC / JERK
    plateau = SPEED / ACC - ramp
    phase = [0.0, ramp, ramp + plateau, 2 * ramp + plateau]
    t_acc = phase[-1]
    knots = [rest_s + k for k in phase] + [rest_s + t_acc + CRUISE_S + k for k in phase]
    values = [0.0, ACC, ACC, 0.0, 0.0, -ACC, -ACC, 0.0]
    stop = rest_s + 2 * t_acc + CRUISE_S
    t = np.arange(int(round((stop + REST_S) * FS))) / FS
    a = np.interp(t, knots, values, left=0.0, right=0.0)
    v = np.cumsum(a) / FS
    return t, a, v, rest_s, stop


def _ride(z_vibration: bool, rest_s=REST_S):
    t, a, v, start, stop = _trip(rest_s)
    rng = np.random.default_rng(7)
    x = (0.2 + 0.05 * np.sin(2 * np.pi * 5.0 * t)
         + 0.02 * np.sin(2 * np.pi * 1.5 * t) * np.abs(v) / SPEED
         + rng.normal(0.0, 0.01, t.size))
    y = 0.02 * np.sin(2 * np.pi * 3.1 * t) * np.abs(v) / SPEED
    z = a + (VIB_MPS2 * np.sin(2 * np.pi * VIB_HZ * t) if z_vibration else 0.0)
    name = "vibrating" if z_vibration else "clean"
    return CabinSignals(x, y, z, FS, 0.0, name, "plain"), start, stop


def test_vibration_at_standstill_does_not_read_as_travel():
    cfg = load_config()
    signals, start, stop = _ride(z_vibration=True)
    report = analyse(signals, cfg, "require")
    b = report.motion.boundaries
    assert b.travel_start_s == pytest.approx(start, abs=TOLERANCE_S)
    assert b.travel_stop_s == pytest.approx(stop, abs=TOLERANCE_S)
    margin = cfg["motion"]["start_margin_s"]
    assert b.ride_start_s == pytest.approx(b.travel_start_s - margin)
    assert b.ride_stop_s == pytest.approx(b.travel_stop_s + margin)
    # the trip's distance: 2 x (acceleration phase at mean speed) + cruise
    t_acc = SPEED / ACC + ACC / JERK
    distance = SPEED * t_acc + SPEED * CRUISE_S
    assert report.motion.motion.travel_distance_m == pytest.approx(distance, rel=0.01)
    assert report.motion.motion.max_velocity_mps == pytest.approx(SPEED, rel=0.01)

    # The reference for x is the same record without the z vibration: x is the same
    # data, so the only way z's vibration reaches x's figure is through the boundaries
    # (and with them the weighting's start-up in the window). The clean ride's window
    # lies at the true boundaries, 3.5 s after the record's start (the start-up has
    # decayed); a whole-record or an unweighted value would measure something else.
    clean, _, _ = _ride(z_vibration=False)
    ref = analyse(clean, cfg, "require")
    assert ref.motion.boundaries.travel_start_s == pytest.approx(start, abs=2 / FS)
    got, want = report.axes["x"].vibration.max_pkpk, ref.axes["x"].vibration.max_pkpk
    assert got == pytest.approx(want, rel=0.01)


def test_a_standing_vibrating_car_has_no_travel():
    t = np.arange(int(20 * FS)) / FS
    for amp, f in ((0.5, 4.0), (2.0, 8.0)):
        az = amp * np.sin(2 * np.pi * f * t)
        assert analyse_motion(az, FS, load_config()["motion"]) is None, (amp, f)


@pytest.mark.parametrize("name", ["Wd", "Wk"])
def test_the_weighting_starts_steady_for_an_offset(name):
    cfg = load_config()["weighting"]
    filt = design_filter(name, FS, cfg)
    x = np.full(int(10 * FS), 0.2)
    at_rest = filt.apply(x)                 # the step from rest: a transient
    steady = filt.apply_steady(x)
    assert np.abs(at_rest).max() > 0.05
    assert np.abs(steady).max() < 1e-9
    # startup_s: the answer to the step from rest is down to the configured fraction of
    # the step there
    n = int(np.ceil(filt.startup_s(cfg["startup_decay_fraction"]) * FS))
    assert np.abs(at_rest[n:]).max() <= cfg["startup_decay_fraction"] * 0.2
    # a sine is weighted the same either way once the start-up is over
    s = np.sin(2 * np.pi * 3.0 * np.arange(x.size) / FS)
    assert filt.apply_steady(s)[n:] == pytest.approx(filt.apply(s)[n:], abs=0.01)


def test_no_window_starts_inside_the_weighting_start_up():
    cfg = load_config()
    signals, start, _ = _ride(z_vibration=False, rest_s=1.0)
    report = analyse(signals, cfg, "require")
    assert report.motion.boundaries.travel_start_s == pytest.approx(start, abs=2 / FS)
    for axis, weighting in (("x", "Wd"), ("y", "Wd"), ("z", "Wk")):
        startup = design_filter(weighting, FS, cfg["weighting"]).startup_s(
            cfg["weighting"]["startup_decay_fraction"])
        assert startup > 1.0  # the ride window (0.5 s) would otherwise start inside it
        assert report.axes[axis].window_s[0] == pytest.approx(startup)
