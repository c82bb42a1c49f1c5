"""Frequency weightings Wk and Wd of ISO 2631-1 (Annex A) / ISO 8041-1 (Annex B).

The analog definition is the product of four factors in the Laplace variable s:

- band-limiting high-pass ``s^2 / (s^2 + s w1/Q1 + w1^2)``, f1 = 0.4 Hz, Q1 = 1/sqrt(2)
- band-limiting low-pass ``w2^2 / (s^2 + s w2/Q2 + w2^2)``, f2 = 100 Hz, Q2 = 1/sqrt(2)
- a-v transition ``(1 + s/w3) / (1 + s/(Q4 w4) + s^2/w4^2)``
- upward step ``(1 + s/(Q5 w5) + s^2/w5^2) / (1 + s/(Q6 w6) + s^2/w6^2) (w5/w6)^2``
  (Wk only)

Digital filter: bilinear sections lose accuracy towards the Nyquist rate (at 256 Hz
about -2.9 dB at 63 Hz, at 1 kHz still 0.15 dB at 80 Hz, at 2 kHz 0.07 dB), so an input slower than
``min_internal_rate_hz`` is first upsampled by an integer factor L with a linear-phase
(delay-compensated, hence zero-phase) Kaiser FIR, filtered by the bilinear sections at
L*fs, and every L-th sample is kept. No second anti-alias filter is needed on the way
down: the weighting is linear and time-invariant, so the upsampled signal stays inside
the original band. Magnitude and phase then follow the analog curve closely up to the
accuracy band (see :func:`WeightingFilter.frequency_response`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from scipy import signal

from twin.errors import InputError


@dataclass(frozen=True)
class Weighting:
    """Parameters of one weighting (ISO 2631-1 Table A.2, frequencies in Hz)."""

    name: str
    f1_hz: float
    f2_hz: float
    f3_hz: float
    f4_hz: float
    q4: float
    f5_hz: float | None = None
    q5: float | None = None
    f6_hz: float | None = None
    q6: float | None = None


# The standard's definitions (not tunable defaults, hence not in config/comfort.toml).
WK = Weighting("Wk", 0.4, 100.0, 12.5, 12.5, 0.63, 2.37, 0.91, 3.35, 0.91)
WD = Weighting("Wd", 0.4, 100.0, 2.0, 2.0, 0.63)
WEIGHTINGS = {"Wk": WK, "Wd": WD}
_Q_BAND = 1.0 / math.sqrt(2.0)


def get_weighting(name: str | Weighting) -> Weighting:
    """Return the :class:`Weighting` named ``"Wk"`` or ``"Wd"`` (or pass one through)."""
    if isinstance(name, Weighting):
        return name
    try:
        return WEIGHTINGS[name]
    except KeyError:
        raise InputError(f"unknown weighting {name!r} (known: Wk, Wd)") from None


def analog_sections(w: Weighting) -> list[tuple[np.ndarray, np.ndarray]]:
    """The analog factors as (b, a) polynomials in s (descending powers), rad/s."""
    w1, w2, w3, w4 = (2 * np.pi * f for f in (w.f1_hz, w.f2_hz, w.f3_hz, w.f4_hz))
    sections = [
        (np.array([1.0, 0.0, 0.0]), np.array([1.0, w1 / _Q_BAND, w1**2])),
        (np.array([w2**2]), np.array([1.0, w2 / _Q_BAND, w2**2])),
        (np.array([w4**2 / w3, w4**2]), np.array([1.0, w4 / w.q4, w4**2])),
    ]
    if w.f5_hz is not None:
        w5, w6 = 2 * np.pi * w.f5_hz, 2 * np.pi * w.f6_hz
        # (1 + s/(Q5 w5) + s^2/w5^2)/(1 + ...w6) * (w5/w6)^2 == monic ratio
        sections.append((np.array([1.0, w5 / w.q5, w5**2]), np.array([1.0, w6 / w.q6, w6**2])))
    return sections


def analog_response(weighting: str | Weighting, f_hz) -> np.ndarray:
    """Complex response of the analog weighting at frequencies ``f_hz``.

    Parameters
    ----------
    weighting : {"Wk", "Wd"} or Weighting
    f_hz : array_like
        Frequencies in Hz.

    Returns
    -------
    ndarray of complex
        H(j 2 pi f); ``abs`` is the weighting factor, ``angle`` its phase.
    """
    s = 2j * np.pi * np.asarray(f_hz, dtype=float)
    h = np.ones_like(s)
    for b, a in analog_sections(get_weighting(weighting)):
        h = h * np.polyval(b, s) / np.polyval(a, s)
    return h


def analog_zpk(w: Weighting) -> tuple[np.ndarray, np.ndarray, float]:
    """Zeros, poles (rad/s) and gain of the analog weighting."""
    zeros, poles, gain = [], [], 1.0
    for b, a in analog_sections(w):
        bt = np.trim_zeros(b, "f")
        zeros.extend(np.roots(bt))
        poles.extend(np.roots(a))
        gain *= bt[0] / a[0]
    return np.array(zeros), np.array(poles), gain


@dataclass(frozen=True)
class WeightingFilter:
    """A digital weighting for one sampling rate.

    Attributes
    ----------
    weighting : Weighting
    fs_hz : float
        Rate of the input and output signals.
    factor : int
        Internal upsampling factor L (1: filtered at ``fs_hz`` directly).
    fir : ndarray
        Interpolation FIR at ``factor * fs_hz`` (gain L included); empty when L = 1.
    sos : ndarray
        Bilinear second-order sections at ``factor * fs_hz``.
    """

    weighting: Weighting
    fs_hz: float
    factor: int
    fir: np.ndarray
    sos: np.ndarray

    @property
    def internal_rate_hz(self) -> float:
        return self.factor * self.fs_hz

    def apply(self, x) -> np.ndarray:
        """Weight the signal ``x`` (sampled at ``fs_hz``, filter starting at rest).

        Parameters
        ----------
        x : array_like, shape (n,)

        Returns
        -------
        ndarray, shape (n,)
        """
        x = np.asarray(x, dtype=float)
        if self.factor == 1:
            return signal.sosfilt(self.sos, x)
        up = signal.upfirdn(self.fir, x, up=self.factor)
        y = signal.sosfilt(self.sos, up)
        delay = (len(self.fir) - 1) // 2
        return np.ascontiguousarray(y[delay::self.factor][: len(x)])

    def frequency_response(self, f_hz) -> np.ndarray:
        """Complex response input-to-output at ``f_hz`` (below fs/2), delay removed."""
        f = np.asarray(f_hz, dtype=float)
        _, h = signal.sosfreqz(self.sos, worN=f, fs=self.internal_rate_hz)
        if self.factor > 1:
            _, hf = signal.freqz(self.fir, worN=f, fs=self.internal_rate_hz)
            delay = (len(self.fir) - 1) // 2
            hf = hf * np.exp(2j * np.pi * f * delay / self.internal_rate_hz) / self.factor
            h = h * hf
        return h


def design_filter(weighting: str | Weighting, fs_hz: float, config: dict) -> WeightingFilter:
    """Design the digital weighting for sampling rate ``fs_hz``.

    Parameters
    ----------
    weighting : {"Wk", "Wd"} or Weighting
    fs_hz : float
        Sampling rate of the signal, Hz; must exceed twice the accuracy band.
    config : dict
        The ``[weighting]`` table of ``config/comfort.toml``.

    Returns
    -------
    WeightingFilter
    """
    w = get_weighting(weighting)
    c = config
    return _design(w, float(fs_hz), c["accuracy_band_hz"], c["min_internal_rate_hz"],
                   c["interpolation_attenuation_db"])


@lru_cache(maxsize=64)
def _design(w: Weighting, fs_hz: float, band_hz: float, min_rate_hz: float,
            atten_db: float) -> WeightingFilter:
    if not fs_hz > 2 * band_hz:
        raise InputError(f"sampling rate {fs_hz:g} Hz is too low for the {w.name} weighting: "
                         f"need more than {2 * band_hz:g} Hz (accuracy band {band_hz:g} Hz)")
    factor = max(1, math.ceil(min_rate_hz / fs_hz - 1e-9))
    rate = factor * fs_hz
    z, p, k = analog_zpk(w)
    zd, pd, kd = signal.bilinear_zpk(z, p, k, rate)
    sos = signal.zpk2sos(zd, pd, kd)
    if factor == 1:
        return WeightingFilter(w, fs_hz, 1, np.zeros(0), sos)
    # Transition band symmetric about the input Nyquist rate, so images of content
    # inside the accuracy band are suppressed by atten_db.
    width = (fs_hz - 2 * band_hz) / (rate / 2)
    ntaps, beta = signal.kaiserord(atten_db, width)
    ntaps |= 1  # odd length: integer group delay
    fir = signal.firwin(ntaps, fs_hz / 2, window=("kaiser", beta), fs=rate) * factor
    return WeightingFilter(w, fs_hz, factor, fir, sos)


def weight(x, fs_hz: float, weighting: str | Weighting, config: dict) -> np.ndarray:
    """Weight ``x`` sampled at ``fs_hz`` by ``weighting`` ("Wk" or "Wd")."""
    return design_filter(weighting, fs_hz, config).apply(x)
