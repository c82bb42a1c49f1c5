"""With the emulator's effects all off the live twin's residual is at the sensor-noise
level; with one effect on (a cabin structural mode at 23 Hz in y) it is not.

"The noise level" is measured, not assumed: it is the residual of the same pipeline
(emulator -> zenoh -> twin live -> zenoh -> recorder of twin/**) on a noise-only
scenario, the demo with no excitation, no rides and smooth rails, so that only the
sensors' noise, bias and quantization reach the twin. Residual rms per axis (the six
cabin IMU channels) in the vibration band, above 0.5 Hz (the comfort weightings start at
0.4 Hz): an IMU cannot tell the sledge's static tilt from its bias, so the twin's
prediction carries slow offsets that change with the car's place in the shaft; they are
not vibration. After the first 5 s (the twin's start and its high-passes settling).
Asserted: effects off <= 1.25 x the floor on the three accelerations (measured: 1.06 to
1.09 x) and <= 2 x on the rates (1.35 to 1.53 x; the twin is a 3-DOF model of a 9-DOF
plant fed with the sledge motion its IMU gives); structural mode on >= 3 x the floor in
y (measured: 7.7 x) (in the first 20 s, while the car rides, less: the stepped sine at rest
excites the mode).
The emulator is seeded, so these figures repeat exactly, and they equal the offline
pipeline's (CarTwin on the plant's blocks in-process).

The emulator runs with --speed 0 (as fast as it can) for 30 s of data (the ride, then
the stepped sine at rest): the twin follows by sample order, not by arrival time, so the
result is the one of real time.
"""


import numpy as np
import pytest
from path_helpers import (
    DEMO,
    STRUCTURAL,
    batches,
    live_run,
    noise_only_scenario,
    residual_series,
)
from scipy import signal

from twin.bus.wire import KIND_BY_NAME
from twin.sim.sledge_motion import LOOKAHEAD

pytestmark = pytest.mark.integration

AXES = KIND_BY_NAME["residual"].channels
SECONDS, SKIP_S = 30, 5.0


def residual_rms(tmp_path, scenario, tag):
    out, summary = live_run(tmp_path, SECONDS, 0, scenario, ["twin/*/*/output/**"], tag)
    car = summary["cars"]["multi/rottweil/car1"]
    expected = SECONDS * 1000 - LOOKAHEAD
    assert car["samples"] == expected and sum(car["bridged_samples"].values()) == 0
    t, r = residual_series(batches(out))
    assert len(t) == expected, "the recorder missed residual batches"
    vib = signal.sosfiltfilt(signal.butter(2, 0.5, "highpass", fs=1000.0, output="sos"), r,
                             axis=0)
    keep = (t - t[0]) * 1e-9 >= SKIP_S
    return np.std(vib[keep], axis=0)


def test_residual_at_noise_level_effects_off_not_with_structural_mode(tmp_path):
    floor = residual_rms(tmp_path, noise_only_scenario(tmp_path), "noise")
    off = residual_rms(tmp_path, DEMO, "demo")
    mode = residual_rms(tmp_path, STRUCTURAL, "mode")
    r_off, r_mode = off / floor, mode / floor
    table = zip(AXES, floor, off, mode, r_off, r_mode, strict=True)
    rows = "\n".join(f"  {a}: floor {f:.3g}, effects off {o:.3g} ({ro:.2f} x), "
                     f"structural mode {m:.3g} ({rm:.2f} x)"
                     for a, f, o, m, ro, rm in table)
    print(f"\nresidual rms after {SKIP_S:.0f} s (of {SECONDS} s):\n{rows}")
    limit = np.array([1.25, 1.25, 1.25, 2.0, 2.0, 2.0])
    assert (r_off <= limit).all(), f"effects off: {dict(zip(AXES, r_off.round(2), strict=True))}"
    assert r_mode[AXES.index("ay")] >= 3.0
