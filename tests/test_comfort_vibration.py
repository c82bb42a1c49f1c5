import numpy as np
import pytest

from twin.comfort.config import load_config
from twin.comfort.vibration import a95, half_cycle_peaks, peak_to_peak, vibration
from twin.comfort.weighting import analog_response, design_filter


def test_a95_index_rule():
    # n = 40: k = 40 - 1 - 2 = 37 -> 38; 38 of 40 (95 %) are <= 38, 37 of 40 are <= 37
    assert a95(np.arange(1, 41)[::-1]) == 38
    assert a95(np.arange(1, 21)) == 19   # 19/20 = 95 % <= 19
    assert a95(np.arange(1, 20)) == 19   # 18/19 < 95 %: the maximum
    assert a95([3.0]) == 3.0
    assert np.isnan(a95([]))


def test_a95_equals_drop_largest_five_percent():
    rng = np.random.default_rng(3)
    for n in range(1, 300):
        v = rng.random(n)
        drop = int(np.floor(0.05 * n))
        assert a95(v) == np.sort(v)[: n - drop].max()


def test_hand_computed_peak_to_peak_sequence():
    x = np.array([-0.5, 0.5, 1.0, 0.5, -0.5, -2.0, -0.5, 0.5, 3.0, 0.5, -0.5, -1.0, -0.5, 0.5])
    peaks = half_cycle_peaks(x, interpolate=False)
    # the first (-0.5) and last (0.5) half-cycles are incomplete
    assert list(peaks.value) == [1.0, -2.0, 3.0, -1.0]
    assert list(peak_to_peak(peaks.value)) == [3.0, 5.0, 4.0]
    r = vibration(x, 1.0, interpolate=False)
    assert (r.max_pkpk, r.a95_pkpk, r.n_pkpk) == (5.0, 5.0, 3)


def test_window_keeps_only_complete_half_cycles_inside():
    x = np.array([-1, 1, 1, -1, -1, 2, 2, -3, -3, 1, -1], dtype=float)
    peaks = half_cycle_peaks(x, start=3, stop=9, interpolate=False)
    assert list(peaks.value) == [2.0]


@pytest.mark.parametrize("fs,f,weighting", [(256, 63.0, "Wk"), (256, 5.0, "Wk"),
                                            (1000, 40.0, "Wd"), (1000, 1.0, "Wd")])
def test_steady_sine_max_and_a95_are_2_a_w(fs, f, weighting):
    amp = 0.3
    t = np.arange(int(40 * fs)) / fs
    filt = design_filter(weighting, fs, load_config()["weighting"])
    w = filt.apply(amp * np.sin(2 * np.pi * f * t))
    r = vibration(w, fs, start=int(20 * fs))
    expected = 2 * amp * abs(analog_response(weighting, f))
    assert r.max_pkpk == pytest.approx(expected, rel=0.005)
    assert r.a95_pkpk == pytest.approx(expected, rel=0.005)


def test_sampled_peaks_would_lose_amplitude_without_interpolation():
    fs, f = 256.0, 80.0
    t = np.arange(int(10 * fs)) / fs
    x = np.sin(2 * np.pi * f * t + 0.3)
    assert vibration(x, fs, interpolate=False).a95_pkpk < 0.95 * 2
    assert vibration(x, fs).a95_pkpk == pytest.approx(2, rel=1e-3)
