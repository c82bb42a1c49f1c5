import numpy as np
import pytest

from twin.comfort.config import load_config
from twin.comfort.weighting import analog_response, design_filter

F_REF = 10 ** (np.array([0, 3, 6, 9, 12, 18]) / 10)
# ISO 8041-1 Annex B design goals (as given in issue 3), 4 significant figures
WK_MAG = [0.4825, 0.5308, 0.9648, 1.037, 0.7743, 0.1857]
WD_MAG = [1.011, 0.8913, 0.5143, 0.2550, 0.1266, 0.02946]
WK_PHASE_DEG = [40.06, 36.45, 20.35, -19.73, -61.84, -137.6]


def _half_unit(values):
    """Half a unit in the last of 4 significant figures: the rounding tolerance."""
    v = np.abs(np.asarray(values))
    return 0.5 * 10 ** (np.floor(np.log10(v)) - 3)


@pytest.mark.parametrize("name,ref", [("Wk", WK_MAG), ("Wd", WD_MAG)])
def test_analog_magnitude_matches_iso8041_to_4_figures(name, ref):
    mag = np.abs(analog_response(name, F_REF))
    assert np.all(np.abs(mag - ref) <= _half_unit(ref) * 1.001)


def test_analog_wk_phase_matches_iso8041():
    phase = np.degrees(np.angle(analog_response("Wk", F_REF)))
    tol = np.array([0.005, 0.005, 0.005, 0.005, 0.005, 0.05]) * 1.001
    assert np.all(np.abs(phase - WK_PHASE_DEG) <= tol)


@pytest.mark.parametrize("name", ["Wk", "Wd"])
@pytest.mark.parametrize("fs", [256, 500, 1000, 2000, 4096])
def test_digital_within_0p1_db_of_analog_up_to_80_hz(name, fs):
    cfg = load_config()["weighting"]
    f = np.geomspace(0.1, 80, 2000)
    ratio = design_filter(name, fs, cfg).frequency_response(f) / analog_response(name, f)
    assert np.abs(20 * np.log10(np.abs(ratio))).max() < 0.1
    assert np.abs(np.degrees(np.angle(ratio))).max() < 1.0


@pytest.mark.parametrize("fs,f", [(256, 63.0), (256, 5.0), (1000, 80.0)])
def test_filtered_sine_has_analog_gain_and_phase(fs, f):
    cfg = load_config()["weighting"]
    t = np.arange(int(30 * fs)) / fs
    y = design_filter("Wk", fs, cfg).apply(np.sin(2 * np.pi * f * t))
    tail = t > 20  # after the 0.4 Hz transient
    # least-squares amplitude and phase of the steady output
    basis = np.column_stack([np.sin(2 * np.pi * f * t[tail]), np.cos(2 * np.pi * f * t[tail])])
    (s, c), *_ = np.linalg.lstsq(basis, y[tail], rcond=None)
    h = analog_response("Wk", f)
    assert abs(np.hypot(s, c) / abs(h) - 1) < 0.0116  # 0.1 dB
    assert abs(np.degrees(np.arctan2(c, s) - np.angle(h))) < 1.0


def test_bilinear_alone_would_miss_at_256_hz():
    """The reason for the upsampling: plain bilinear sections at 256 Hz."""
    from scipy import signal

    from twin.comfort.weighting import WK, analog_zpk
    sos = signal.zpk2sos(*signal.bilinear_zpk(*analog_zpk(WK), 256.0))
    _, h = signal.sosfreqz(sos, worN=[63.0], fs=256.0)
    assert 20 * np.log10(abs(h[0] / analog_response("Wk", 63.0))) < -2.0


@pytest.mark.parametrize("name", ["Wk", "Wd"])
@pytest.mark.parametrize("fs", [256, 500, 1000])
def test_folded_filter_equals_upsample_filter_decimate_chain(name, fs):
    """The one filter at fs gives the output of the chain it was folded from."""
    from scipy import signal

    from twin.comfort.weighting import bilinear_sections, get_weighting, interpolation_fir
    cfg = load_config()["weighting"]
    filt = design_filter(name, fs, cfg)
    fir = interpolation_fir(fs, filt.factor, cfg["accuracy_band_hz"],
                            cfg["interpolation_attenuation_db"])
    sos = bilinear_sections(get_weighting(name), filt.internal_rate_hz)
    x = np.random.default_rng(5).standard_normal(int(20 * fs))
    chain = signal.sosfilt(sos, signal.upfirdn(fir, x, up=filt.factor))
    chain = chain[(len(fir) - 1) // 2::filt.factor][: x.size]
    assert np.abs(filt.apply(x) - chain).max() < 1e-6 * chain.std()


@pytest.mark.parametrize("fs", [256, 500, 1000, 2000])
def test_weighting_has_an_exact_zero_at_dc(fs):
    y = design_filter("Wk", fs, load_config()["weighting"]).apply(np.ones(60 * fs))
    assert abs(y[-10 * fs]) < 1e-10
