"""The black box of what the gap diagnosis misses (twin.gap.blackbox), on data made by
scipy.signal (not by the project's model): stepped sines on one input then the other
and broadband inputs, residuals of a known mode plus white noise at the weights' level."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy import signal

from twin.errors import InputError
from twin.gap.blackbox import describe_missing
from twin.gap.settings import load_settings

FS = 1000.0
BAND = (0.5, 80.0)
STEPS_HZ = (3, 4.7, 5.5, 6, 7.5, 9.5, 12, 16, 21, 27, 34)
STEP_S = 1.5
NOISE = np.array([0.01, 0.01, 0.01, 0.002, 0.002, 0.002])  # m/s^2, rad/s (white, at FS)
SOS = signal.butter(4, BAND, "bandpass", fs=FS, output="sos")
# 1 / the variance of that noise band-passed, as the diagnosis's noise floor is
_f, _h = signal.sosfreqz(SOS, worN=8192, fs=FS)
WEIGHTS = 1.0 / (NOISE ** 2 * np.mean(np.abs(_h) ** 2))
AY, GZ, AX = 1, 5, 0


def bandpass(x, band=BAND):
    return signal.sosfilt(signal.butter(4, band, "bandpass", fs=FS, output="sos"), x, axis=0)



def stepped_inputs(amplitude_N=200.0, rest_s=2.0, ramp_s=0.0):
    """Stepped sines on input 1, a rest, then on input 2; the mask leaves out the first
    rest_s and the rest between the two (separate records). ``ramp_s``: each step
    faded in and out over this long (raised cosine), so that it rings no mode."""
    step = int(STEP_S * FS)
    rest = int(rest_s * FS)
    n = rest + 2 * len(STEPS_HZ) * step + rest
    u = np.zeros((n, 2))
    mask = np.zeros(n, dtype=bool)
    t = np.arange(step) / FS
    fade = np.clip(np.minimum(t, t[-1] - t) / ramp_s, 0, 1) if ramp_s else np.ones(step)
    k = rest
    for col in (0, 1):
        for f in STEPS_HZ:
            u[k:k + step, col] = amplitude_N * np.sin(2 * np.pi * f * t) \
                * (0.5 - 0.5 * np.cos(np.pi * fade))
            k += step
        if col == 0:
            k += rest
    mask[rest:rest + len(STEPS_HZ) * step] = True
    mask[2 * rest + len(STEPS_HZ) * step:] = True
    return u, mask


def broadband_inputs(seconds=30.0, rms_N=100.0, seed=1):
    rng = np.random.default_rng(seed)
    n = int(seconds * FS)
    u = bandpass(rms_N * rng.standard_normal((n, 2)))
    mask = np.ones(n, dtype=bool)
    mask[:2000] = False
    mask[int(n / 2):int(n / 2) + 300] = False  # two records
    return u, mask


INPUTS = {"stepped": stepped_inputs, "smooth steps": lambda: stepped_inputs(ramp_s=0.3),
          "broadband": lambda: broadband_inputs()}


def mode(u, f_hz, zeta, gain):
    """gain * w^2 / (s^2 + 2 zeta w s + w^2) applied to u (zero-order hold)."""
    w = 2 * np.pi * f_hz
    b, a, _ = signal.cont2discrete(([w ** 2], [1, 2 * zeta * w, w ** 2]), 1 / FS, "zoh")
    return gain * signal.lfilter(np.ravel(b), a, u)


def residual_of(u, parts, seed=2):
    """White noise at the weights' level plus, per (input, axis, f, zeta, gain), a mode."""
    rng = np.random.default_rng(seed)
    y = NOISE * rng.standard_normal((len(u), 6))
    for i, axis, f, zeta, gain in parts:
        y[:, axis] += mode(u[:, i], f, zeta, gain)
    return bandpass(y)


def run(u, y, mask, band=BAND, **kw):
    return describe_missing(bandpass(u, band), ("f1", "f2"), y, WEIGHTS, FS, mask, band,
                            kw or None)


def the_pole(res, f_hz):
    assert res.poles, res.sentence()
    return min(res.poles, key=lambda p: abs(p.f_hz - f_hz))


def mode_31(u):
    """On ay and (weaker, in noise-floor units) gz: excess 2.5 to 5 over the floor."""
    return [(1, AY, 31.0, 0.02, 1e-4), (1, GZ, 31.0, 0.02, 1.4e-5)]


@pytest.mark.slow
@pytest.mark.parametrize("case", list(INPUTS))
def test_a_31_hz_mode_driven_by_f2_seen_on_ay(case):
    """31 Hz lies between the steps at 27 and 34 Hz; with smooth steps only their steady
    responses tell of it (no ring-down at the step changes)."""
    u, mask = INPUTS[case]()
    res = run(u, residual_of(u, mode_31(u)), mask)
    p = the_pole(res, 31.0)
    print(case, res.sentence(), p, res.explained_excess, p.f_hz / 31 - 1, p.zeta / 0.02 - 1)
    assert abs(p.f_hz - 31.0) / 31.0 < 0.03
    assert abs(p.zeta - 0.02) / 0.02 < 0.4
    assert 0 < p.f_rel_se < 0.01 and 0 < p.zeta_rel_se < 0.2
    assert p.input == "f2" and p.axis == "ay" and "gz" in p.also_on
    assert res.explained > 0.5 and res.order == 2
    assert 0.8 < res.explained_excess < 1.05
    text = res.sentence()
    assert "lightly damped mode at 31" in text and "driven by f2" in text
    assert "seen mostly on ay (and gz" in text
    d = json.loads(json.dumps(res.to_dict()))
    assert d["poles"][0]["input"] == "f2" and d["sentence"] == text


@pytest.mark.slow
def test_a_12_hz_mode_driven_by_f1():
    u, mask = stepped_inputs()
    res = run(u, residual_of(u, [(0, AX, 12.0, 0.05, 1e-4)]), mask)
    p = the_pole(res, 12.0)
    print(res.sentence(), p)
    assert abs(p.f_hz - 12.0) / 12.0 < 0.03
    assert abs(p.zeta - 0.05) / 0.05 < 0.4
    assert p.input == "f1" and p.axis == "ax"
    assert res.input == "f1"


@pytest.mark.slow
@pytest.mark.parametrize("case", ["stepped", "broadband"])
def test_pure_noise_claims_nothing(case):
    u, mask = INPUTS[case]()
    res = run(u, residual_of(u, []), mask)
    print(res.held_out)
    assert res.order == 0 and res.poles == []
    assert res.explained < load_settings()["blackbox"]["min_explained"]
    assert "not driven by the measured inputs" in res.sentence()
    json.dumps(res.to_dict())


def test_ringing_that_no_input_drives_claims_nothing():
    """A 31 Hz mode on ay driven by an unmeasured force: the free responses of the
    fitted poles must not pass for a model of the inputs."""
    u, mask = broadband_inputs()
    hidden = 200.0 * np.random.default_rng(5).standard_normal(len(u))
    y = residual_of(u, [])
    y[:, AY] += bandpass(mode(hidden, 31.0, 0.02, 2.5e-4))
    res = run(u, y, mask)
    print(res.held_out)
    assert res.order == 0 and res.poles == []


@pytest.mark.slow
def test_a_mode_outside_the_band_is_not_reported():
    band = (0.5, 20.0)
    u, mask = broadband_inputs()
    y = bandpass(residual_of(u, [(1, AY, 45.0, 0.02, 2.5e-4)]), band)
    res = run(u, y, mask, band=band)
    print(res.sentence(), res.poles)
    assert all(band[0] <= p.f_hz <= band[1] for p in res.poles)
    assert not any(abs(p.f_hz - 45.0) < 5 for p in res.poles)


def good_args():
    u, mask = broadband_inputs(seconds=6.0)
    return [u, ("f1", "f2"), np.zeros((len(u), 6)), WEIGHTS, FS, mask, BAND]


@pytest.mark.parametrize("k, bad, words", [
    (0, np.zeros((10, 2)), "residual must be"),
    (0, np.zeros(6000), "inputs must be (n, m)"),
    (1, ("f1",), "input_names"),
    (2, np.zeros((6000, 5)), "residual must be"),
    (3, np.ones(5), "weights"),
    (3, -np.ones(6), "weights"),
    (4, 0.0, "fs_hz"),
    (5, np.zeros(6000, dtype=bool), "selects no samples"),
    (5, np.ones(6000), "mask must be"),
    (6, (80.0, 10.0), "band_hz"),
    (6, (1.0, 600.0), "band_hz"),
])
def test_bad_input_says_what_is_wrong(k, bad, words):
    args = good_args()
    args[k] = bad
    with pytest.raises(InputError, match=words.replace("(", r"\(").replace(")", r"\)")):
        describe_missing(*args)


def test_nan_and_unknown_settings_are_refused():
    args = good_args()
    args[2] = args[2].copy()
    args[2][4000, 1] = np.nan
    with pytest.raises(InputError, match="residual hold NaN"):
        describe_missing(*args)
    with pytest.raises(InputError, match="unknown key"):
        describe_missing(*good_args(), settings={"max_order": 4})
    args = good_args()
    args[5] = np.zeros(6000, dtype=bool)
    args[5][100:200] = True  # 0.1 s: shorter than min_record_s
    with pytest.raises(InputError, match="no record of at least"):
        describe_missing(*args)
