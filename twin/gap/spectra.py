"""Bands, band-passing, power spectra and the noise floor of the twin's residual.

The residual's noise floor is not the cabin IMU's noise alone: the twin is driven by
the sledge IMU and the drives' force readings, whose noise it carries into its
prediction (the sledge's angular acceleration is a differentiated gyro signal, and
the frame's modes shape what passes). So the floor is measured, not assumed: the white
noise level of every sensor channel is read from the recording where nothing but noise
lives (``[noise] white_band``), and the twin is run on noise of those levels alone;
the residual of that run is the floor, band by band.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from twin.gap.data import GapData
from twin.params import Params


def fractional_octave_bands(f_lo_hz: float, f_hi_hz: float, per_octave: int = 3
                            ) -> np.ndarray:
    """(nb, 2) band edges: base-10 fractional-octave bands (IEC 61260 mid-band
    frequencies 10^(k / (10 per_octave / 3))) covering [f_lo, f_hi]."""
    step = 3.0 / (10.0 * per_octave)  # decades per band
    k = np.arange(np.floor(np.log10(f_lo_hz) / step), np.ceil(np.log10(f_hi_hz) / step) + 1)
    mid = 10.0 ** (k * step)
    half = 10.0 ** (step / 2)
    edges = np.column_stack([mid / half, mid * half])
    keep = (edges[:, 1] > f_lo_hz) & (edges[:, 0] < f_hi_hz)
    edges = edges[keep]
    edges[0, 0] = max(edges[0, 0], f_lo_hz)
    edges[-1, 1] = min(edges[-1, 1], f_hi_hz)
    return edges


class BandPass:
    """The analysis band-pass (Butterworth, causal, state from rest), applied down the
    rows; causal so that it is one pass and the held-out parts see no future."""

    def __init__(self, f_lo_hz: float, f_hi_hz: float, fs_hz: float, order: int):
        self.sos = signal.butter(order, [f_lo_hz, f_hi_hz], "bandpass", fs=fs_hz,
                                 output="sos")

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return signal.sosfilt(self.sos, x, axis=0)


def sos_response(sos: np.ndarray, f_hz: np.ndarray, fs_hz: float) -> np.ndarray:
    """The complex response of a filter in second-order sections at ``f_hz``."""
    return signal.sosfreqz(sos, worN=f_hz, fs=fs_hz)[1]


def psd(x: np.ndarray, fs_hz: float, nperseg: int):
    """One-sided Welch PSD down the rows: (f (nf,), S (nf, channels)) in units^2 / Hz."""
    nperseg = min(nperseg, len(x))
    return signal.welch(x, fs=fs_hz, nperseg=nperseg, axis=0, detrend="constant")


def band_power(f: np.ndarray, S: np.ndarray, bands: np.ndarray) -> np.ndarray:
    """(nb, channels) power (units^2) of a PSD in each band."""
    df = f[1] - f[0]
    return np.array([S[(f >= lo) & (f < hi)].sum(axis=0) * df for lo, hi in bands])


def white_levels(x: np.ndarray, fs_hz: float, lo_hz: float, hi_hz: float, nperseg: int
                 ) -> np.ndarray:
    """Per channel, the white noise's rms at the sample rate, from the median PSD level
    in [lo, hi] (the median: a stray line there does not lift it)."""
    f, S = psd(x, fs_hz, nperseg)
    m = (f >= lo_hz) & (f <= hi_hz)
    return np.sqrt(np.median(S[m], axis=0) * fs_hz / 2)


def noise_only_data(data: GapData, settings: dict) -> GapData:
    """White noise of the recording's own sensor levels on a car at rest: what the
    residual would be if the twin were exact."""
    cfg = settings["noise"]
    lo, hi, nps = cfg["white_band_lo_hz"], cfg["white_band_hi_hz"], cfg["nperseg"]
    fs = data.fs_hz
    n = min(len(data), int(round(cfg["simulate_s"] * fs)))
    rng = np.random.default_rng(cfg["seed"])
    levels = {name: white_levels(getattr(data, name), fs, lo, hi, nps)
              for name in ("cabin", "sledge", "forces_N")}
    gravity = np.median(data.sledge[:, :3], axis=0)

    def noise(name):
        return levels[name] * rng.standard_normal((n, len(levels[name])))

    sledge = noise("sledge")
    sledge[:, :3] += gravity
    cabin = noise("cabin")
    return GapData(data.t_s[:n], fs, cabin, sledge, noise("forces_N"), np.zeros((n, 3)),
                   f"noise of {data.source}", data.car)


def noise_floor_psd(data: GapData, params: Params, settings: dict):
    """(f, S): the PSD of the residual that the sensors' noise alone leaves (cabin IMU
    channels), from a twin run on :func:`noise_only_data`."""
    from twin.gap.replay import replay
    noise = noise_only_data(data, settings)
    run = replay(noise, params)
    skip = int(round(settings["analysis"]["settle_s"] * data.fs_hz))
    return psd(run.residual[skip:], data.fs_hz, settings["noise"]["nperseg"])


def analysis_bands(f: np.ndarray, analysis: dict) -> np.ndarray:
    """(nb, 2) the fractional-octave bands of the gap map over the analysis band, the
    lowest merged upwards until each holds two lines of the PSD grid ``f`` (a band
    needs two to hold a power)."""
    bands = fractional_octave_bands(analysis["f_lo_hz"], analysis["f_hi_hz"],
                                    analysis["bands_per_octave"])
    while len(bands) > 1 and ((f >= bands[0, 0]) & (f < bands[0, 1])).sum() < 2:
        bands = np.vstack([[bands[0, 0], bands[1, 1]], bands[2:]])
    return bands


def floor_variance(f: np.ndarray, S: np.ndarray, sos: np.ndarray, fs_hz: float
                   ) -> np.ndarray:
    """(6,) the variance of a floor of PSD ``S`` (per channel) after the filter ``sos``."""
    h = np.abs(sos_response(sos, f, fs_hz)) ** 2
    return (S * h[:, None]).sum(axis=0) * (f[1] - f[0])
