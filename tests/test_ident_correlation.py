"""Orthogonal correlation and step detection against signals with known answers."""

import numpy as np
import pytest
from scipy import signal

from twin.errors import InputError
from twin.ident.config import load_config
from twin.ident.correlation import correlate, estimate, find_windows
from twin.ident.plan import make_plan

FS = 1000.0


@pytest.fixture(scope="module")
def cfg():
    return load_config()


def _biquad():
    # a lightly damped digital resonator at 9 Hz: poles at radius 0.995
    r, th = 0.995, 2 * np.pi * 9.0 / FS
    return [0.3, -0.1, 0.05], [1.0, -2 * r * np.cos(th), r * r]


@pytest.mark.parametrize("f_hz", [2.5, 7.3, 9.0, 23.7])
def test_correlation_equals_analytic_response(f_hz):
    b, a = _biquad()
    n_per = 12
    t = np.arange(int(6 * FS) + int(round(n_per * FS / f_hz))) / FS
    u = 300 * np.sin(2 * np.pi * f_hz * t + 0.4)
    y = signal.lfilter(b, a, u)
    start = int(6 * FS)  # 0.995^6000 ~ 1e-13: the transient is gone
    stop = start + int(round(n_per * FS / f_hz))
    # an integer number of periods need not be an integer number of samples
    out = correlate(u[start:stop], y[start:stop, None], FS, f_hz, n_per)
    _, H = signal.freqz(b, a, worN=[f_hz], fs=FS)
    assert abs(out["G"][0] - H[0]) <= 1e-6 * abs(H[0])
    assert out["stderr"][0] < 1e-6 * abs(H[0])


def test_harmonics_of_a_static_nonlinearity():
    f_hz, A, a2, a3 = 5.0, 2.0, 0.05, 0.02
    t = np.arange(int(10 * FS / f_hz)) / FS
    u = A * np.sin(2 * np.pi * f_hz * t)
    y = u + a2 * u ** 2 + a3 * u ** 3
    out = correlate(u, y[:, None], FS, f_hz, 10)
    y1 = A + 0.75 * a3 * A ** 3            # sin^3 = (3 sin - sin 3x) / 4
    assert abs(out["G"][0] - y1 / A) < 1e-9
    assert out["h2"][0] == pytest.approx(0.5 * a2 * A ** 2 / y1, rel=1e-6)
    assert out["h3"][0] == pytest.approx(0.25 * a3 * A ** 3 / y1, rel=1e-6)


def _plan_signal(cfg, freqs=(3.0, 8.0, 14.5)):
    plan_cfg = dict(cfg["plan"], f_start_hz=freqs[0])
    plan = make_plan(plan_cfg, 1.0)
    steps = tuple(s for s in plan.steps if s.f_hz in freqs)
    from twin.ident.plan import Plan
    return Plan(steps).to_signal(FS)


def test_steps_found_from_the_data(cfg):
    t, force, _ = _plan_signal(cfg)
    det = dict(cfg["detect"], settle_s=1.0)
    ws = find_windows(force, np.zeros_like(force), FS, det)
    assert [w.f_hz for w in ws] == pytest.approx([3.0, 8.0, 14.5], rel=1e-5)
    for w in ws:
        assert w.n_periods >= cfg["plan"]["min_periods"]
        seg = force[w.start:w.stop]
        assert np.ptp(np.abs(seg)) > 0 and np.max(np.abs(seg)) <= cfg["plan"]["amplitude_N"]


def test_no_excitation(cfg):
    z = np.zeros(5000)
    with pytest.raises(InputError, match="no excitation"):
        find_windows(z, z + 0.1, FS, cfg["detect"])


def test_steps_too_short(cfg):
    t = np.arange(2000) / FS
    f = 400 * np.sin(2 * np.pi * 1.0 * t)   # two periods of 1 Hz, settle 4 s asked
    with pytest.raises(InputError, match="too short"):
        find_windows(f, np.zeros_like(f), FS, cfg["detect"])


def test_both_actuators_at_once(cfg):
    t, force, _ = _plan_signal(cfg)
    det = dict(cfg["detect"], settle_s=1.0)
    with pytest.raises(InputError, match="both actuators active"):
        find_windows(force, 0.5 * force[::-1], FS, det)


def test_nan_named(cfg):
    t, force, _ = _plan_signal(cfg)
    Y = np.zeros((len(force), 3))
    Y[100, 1] = np.nan
    with pytest.raises(InputError, match="ay.*not finite"):
        estimate(force, np.zeros_like(force), Y, FS, dict(cfg["detect"], settle_s=1.0))


def test_a_drive_overshoot_after_the_ramp_does_not_hide_the_step(cfg):
    """A current loop overshoots by a few % for two or three periods after the ramp in
    (the emulator's PI drive at 9.5 Hz: 202 N, then 196 N); the step is the hold after."""
    t, force, _ = _plan_signal(cfg)
    det = dict(cfg["detect"], settle_s=1.0)
    clean = find_windows(force, np.zeros_like(force), FS, det)
    bumped = force.copy()
    for w in clean:  # +3 % over the three periods before each window's settle time
        f = w.f_hz
        i0 = int(w.start - (det["settle_s"] + 3.0 / f) * FS)
        bumped[i0:i0 + int(3.0 / f * FS)] *= 1.03
    ws = find_windows(bumped, np.zeros_like(bumped), FS, det)
    assert [w.f_hz for w in ws] == pytest.approx([w.f_hz for w in clean], rel=1e-6)
    for w, c in zip(ws, clean, strict=True):
        assert w.amplitude_N == pytest.approx(c.amplitude_N, rel=2e-3)
