"""Coherence, unwrapped phase and the MATLAB (idfrd) file of ``twin ident frf``.

The recording is built here from known systems: a stepped sine on actuator 1 (the
project's plan) through digital resonators, one output clean, one with white noise of a
known level, one pure noise; so every figure has an answer to be checked against.
"""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy import signal
from scipy.io import loadmat

from twin.ident.config import load_config
from twin.ident.correlation import coherence, correlate
from twin.ident.plan import Plan, make_plan
from twin.interchange import write_csv

ROOT = Path(__file__).resolve().parents[1]
FS = 1000.0
FREQS = (3.0, 8.0, 14.5)
NOISE_RMS = 0.5  # m/s^2 on ay and az: ay's coherence 0.7 to 0.99 over the steps


def _resonator(f0_hz, r=0.995, gain=0.3):
    th = 2 * np.pi * f0_hz / FS
    return [gain, -0.1, 0.05], [1.0, -2 * r * np.cos(th), r * r]


def _noisy_periods(amp, noise_rms, n_periods, f_hz, seed):
    """Input and output (amp * sin + white noise) over ``n_periods`` whole periods."""
    n = int(round(n_periods * FS / f_hz))
    t = np.arange(n) / FS
    u = 100 * np.sin(2 * np.pi * f_hz * t)
    y = amp * np.sin(2 * np.pi * f_hz * t + 0.3)
    y = y + np.random.default_rng(seed).normal(0, noise_rms, n)
    return u, y[:, None]


def test_coherence_is_one_without_noise_and_follows_the_noise_level():
    f_hz, n_per = 5.0, 160  # the estimate spreads by 0.02 over seeds
    u, y = _noisy_periods(0.1, 0.0, n_per, f_hz, 0)
    assert correlate(u, y, FS, f_hz, n_per)["coherence"][0] == pytest.approx(1.0, abs=1e-12)
    # white noise of variance s^2 puts v = E|N_k|^2 = 4 s^2 / n into each period's phasor
    # (n samples a period): gamma^2 = A^2 / (A^2 + v). With the same input phasor in
    # every period the estimate is |mean Y_k|^2 / mean |Y_k|^2, whose expectation is
    # (A^2 + v / N) / (A^2 + v) = gamma^2 + (1 - gamma^2) / N for N periods
    amp, s = 0.1, 0.5
    u, y = _noisy_periods(amp, s, n_per, f_hz, 1)
    n = FS / f_hz
    true = amp ** 2 / (amp ** 2 + 4 * s ** 2 / n)
    expect = true + (1 - true) / n_per
    got = correlate(u, y, FS, f_hz, n_per)["coherence"][0]
    assert got == pytest.approx(expect, abs=0.05)
    assert 0.4 < got < 0.95  # the noise shows, the sine still dominates
    # an output that does not answer the input: gamma^2 ~ 1/N
    u, y = _noisy_periods(0.0, s, n_per, f_hz, 2)
    assert correlate(u, y, FS, f_hz, n_per)["coherence"][0] < 5.0 / n_per


def test_coherence_of_one_period_is_not_a_measurement():
    ph = np.array([[1.0 + 0j, 2.0 + 1j]])
    assert np.isnan(coherence(ph)).all()


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    cfg = load_config()
    plan = make_plan(dict(cfg["plan"], f_start_hz=FREQS[0]), 1.0)
    plan = Plan(tuple(s for s in plan.steps if s.f_hz in FREQS))
    t, force, _ = plan.to_signal(FS)
    # two resonances: the phase of ax passes 2 x 180 degrees, so wrapping would show
    b1, a1 = _resonator(6.0)
    b2, a2 = _resonator(11.0)
    ax = signal.lfilter(b2, a2, signal.lfilter(b1, a1, force)) * 1e-3
    ay = signal.lfilter(*_resonator(9.0), force) * 1e-5
    ay = ay + np.random.default_rng(3).normal(0, NOISE_RMS, len(t))
    az = np.random.default_rng(4).normal(0, NOISE_RMS, len(t))  # no answer at all
    path = tmp_path_factory.mktemp("frf") / "stepped.csv"
    write_csv(path, {"t": t, "f1": force, "f2": np.zeros_like(force),
                     "cabin_ax": ax, "cabin_ay": ay, "cabin_az": az})
    return path


def _twin(*args):
    return subprocess.run([sys.executable, "-m", "twin.cli", *args], cwd=ROOT,
                          capture_output=True, text=True, timeout=300)


@pytest.mark.integration
def test_frf_json_and_mat_file(recording, tmp_path):
    mat = tmp_path / "frf.mat"
    png = tmp_path / "bode.png"
    p = _twin("ident", "frf", str(recording), "--settle-s", "1.0", "--json",
              "--mat", str(mat), "--plot", str(png))
    assert p.returncode == 0, p.stderr
    (resp,) = json.loads(p.stdout)["responses"]
    f_hz = np.array(resp["f_hz"])
    assert f_hz == pytest.approx(FREQS, rel=1e-5)
    G = np.array([[complex(*z) for z in resp[c]] for c in ("ax", "ay", "az")])  # (3, nf)

    # unwrapped phase: the angle of G up to whole turns, continuous along frequency
    ph = np.array([resp["phase_rad"][c] for c in ("ax", "ay", "az")])
    turns = (ph - np.angle(G)) / (2 * np.pi)
    assert turns == pytest.approx(np.round(turns), abs=1e-9)
    assert np.all(np.abs(np.diff(ph, axis=1)) <= np.pi)
    # analytic check for the clean channel: the phase of the resonators, unwrapped
    _, h1 = signal.freqz(*_resonator(6.0), worN=f_hz, fs=FS)
    _, h2 = signal.freqz(*_resonator(11.0), worN=f_hz, fs=FS)
    want = np.unwrap(np.angle(h1 * h2))
    assert ph[0] - ph[0][0] == pytest.approx(want - want[0], abs=1e-3)
    assert ph[0][-1] - ph[0][0] < -np.pi  # more than half a turn: a wrapped phase would jump

    coh = {c: np.array(resp["coherence"][c], float) for c in ("ax", "ay", "az")}
    assert coh["ax"] == pytest.approx(1.0, abs=1e-6)  # CSV digits, the transient tail
    assert np.all(coh["ay"] < 1 - 1e-6) and np.all(coh["ay"] > 0.5)
    assert np.all(coh["az"] < 0.5)

    m = loadmat(mat)
    nf = len(FREQS)
    assert m["R"].shape == (3, 1, nf) and np.iscomplexobj(m["R"])
    assert m["R"][:, 0, :] == pytest.approx(G, rel=1e-12)
    assert m["w"].shape == (nf, 1) and m["f_hz"].shape == (nf, 1)
    assert m["w"][:, 0] == pytest.approx(2 * np.pi * f_hz, rel=1e-12)
    assert m["f_hz"][:, 0] == pytest.approx(f_hz, rel=1e-12)
    assert float(m["Ts"][0, 0]) == pytest.approx(1 / FS, rel=1e-9)
    assert m["coherence"].shape == (3, 1, nf)
    assert m["coherence"][1, 0, :] == pytest.approx(coh["ay"], rel=1e-12)
    assert m["stderr"][:, 0, :] == pytest.approx(
        np.array([resp["stderr"][c] for c in ("ax", "ay", "az")]), rel=1e-12)
    cells = {k: [str(np.asarray(v).ravel()[0]) for v in m[k].ravel()]  # cell of strings
             for k in ("InputName", "InputUnit", "OutputName", "OutputUnit")}
    assert cells == {"InputName": ["f1_e0"], "InputUnit": ["N"],
                     "OutputName": ["cabin_ax", "cabin_ay", "cabin_az"],
                     "OutputUnit": ["m/s^2"] * 3}
    assert png.stat().st_size > 10_000


@pytest.mark.integration
def test_mat_into_a_missing_folder_is_exit_2(recording, tmp_path):
    p = _twin("ident", "frf", str(recording), "--settle-s", "1.0",
              "--mat", str(tmp_path / "nowhere" / "frf.mat"))
    assert p.returncode == 2 and "does not exist" in p.stderr
