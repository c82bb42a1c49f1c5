"""Frequency weightings Wk and Wd of ISO 2631-1 (Annex A) / ISO 8041-1 (Annex B).

The analog definition is the product of four factors in the Laplace variable s:

- band-limiting high-pass ``s^2 / (s^2 + s w1/Q1 + w1^2)``, f1 = 0.4 Hz, Q1 = 1/sqrt(2)
- band-limiting low-pass ``w2^2 / (s^2 + s w2/Q2 + w2^2)``, f2 = 100 Hz, Q2 = 1/sqrt(2)
- a-v transition ``(1 + s/w3) / (1 + s/(Q4 w4) + s^2/w4^2)``
- upward step ``(1 + s/(Q5 w5) + s^2/w5^2) / (1 + s/(Q6 w6) + s^2/w6^2) (w5/w6)^2``
  (Wk only)

Digital filter: bilinear sections lose accuracy towards the Nyquist rate (at 256 Hz
about -2.9 dB at 63 Hz, at 1 kHz still 0.15 dB at 80 Hz, at 2 kHz 0.07 dB), so for an
input slower than ``min_internal_rate_hz`` the filter is designed as: upsample by an
integer factor L, interpolate with a linear-phase (delay-compensated, hence zero-phase)
Kaiser FIR, filter by the bilinear sections at L*fs, keep every L-th sample. No second
anti-alias filter is needed on the way down: the weighting is linear and time-invariant,
so the upsampled signal stays inside the original band.

That chain is never run at L*fs: it is folded exactly into one filter at the input rate
(see :func:`_fold`), which costs a single ``sosfilt`` of a few more sections at fs
instead of an FIR and an IIR at L*fs. Magnitude and phase follow the analog curve
closely up to the accuracy band (see :func:`WeightingFilter.frequency_response`).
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
        Design upsampling factor L (1: bilinear sections at ``fs_hz`` directly).
    sos : ndarray
        Second-order sections at ``fs_hz`` (the upsample-filter-decimate chain folded).
    advance : int
        Samples by which the output of ``sos`` is advanced: the interpolation FIR's
        delay, removed so the weighting is not delayed (0 when L = 1).
    """

    weighting: Weighting
    fs_hz: float
    factor: int
    sos: np.ndarray
    advance: int = 0

    @property
    def internal_rate_hz(self) -> float:
        """Rate L*fs at which the bilinear sections were designed."""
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
        if self.advance == 0:
            return signal.sosfilt(self.sos, x)
        # y[n] = w[n + advance]: the last outputs need the response to the zeros after x
        y, state = signal.sosfilt(self.sos, x, zi=np.zeros((len(self.sos), 2)))
        tail, _ = signal.sosfilt(self.sos, np.zeros(self.advance), zi=state)
        return np.concatenate([y[self.advance:], tail])[: len(x)]

    def apply_steady(self, x) -> np.ndarray:
        """Weight ``x`` with the filter started in its steady state for ``x[0]``.

        As if the first sample had been applied forever: a constant offset at the start
        (gravity residue, a tilted sensor) gives no start-up step, since the weighting's
        high-pass answers a constant with zero. What the record's first samples carry
        besides a constant still starts the filter; :meth:`startup_s` says for how long.
        """
        x = np.asarray(x, dtype=float)
        if x.size == 0:
            return x.copy()
        zi = signal.sosfilt_zi(self.sos) * x[0]
        y, state = signal.sosfilt(self.sos, x, zi=zi)
        if self.advance == 0:
            return y
        # y[n] = w[n + advance]: the last outputs need the response to x held after its end
        tail, _ = signal.sosfilt(self.sos, np.full(self.advance, x[-1]), zi=state)
        return np.concatenate([y[self.advance:], tail])[: len(x)]

    def startup_s(self, decay_fraction: float) -> float:
        """Time (s) for the slowest pole's start-up transient to decay to ``decay_fraction``
        of its initial size (the 0.4 Hz band-limiting high-pass: 2.6 s for 1 %)."""
        radius = max(float(np.max(np.abs(np.roots(sec[3:])))) for sec in self.sos)
        if radius <= 0.0:
            return self.advance / self.fs_hz
        return (math.log(decay_fraction) / math.log(radius) + self.advance) / self.fs_hz

    def frequency_response(self, f_hz) -> np.ndarray:
        """Complex response input-to-output at ``f_hz`` (below fs/2), advance included.

        This is the response of exactly what :meth:`apply` computes (including the tiny
        images the interpolation FIR lets through), not a model of it.
        """
        f = np.asarray(f_hz, dtype=float)
        _, h = signal.sosfreqz(self.sos, worN=f, fs=self.fs_hz)
        return h * np.exp(2j * np.pi * f * self.advance / self.fs_hz)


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
    sos = bilinear_sections(w, factor * fs_hz)
    if factor == 1:
        return WeightingFilter(w, fs_hz, 1, sos)
    fir = interpolation_fir(fs_hz, factor, band_hz, atten_db)
    folded, advance = _fold(fir, sos, factor)
    return WeightingFilter(w, fs_hz, factor, folded, advance)


def bilinear_sections(w: Weighting, rate_hz: float) -> np.ndarray:
    """Second-order sections of the bilinear transform of the weighting at ``rate_hz``."""
    z, p, k = analog_zpk(w)
    return signal.zpk2sos(*signal.bilinear_zpk(z, p, k, rate_hz))


def interpolation_fir(fs_hz: float, factor: int, band_hz: float, atten_db: float
                      ) -> np.ndarray:
    """Odd-length Kaiser low-pass interpolating ``fs_hz`` by ``factor`` (gain included).

    The transition band is symmetric about the input Nyquist rate, so images of content
    inside the accuracy band are suppressed by ``atten_db``; the odd length gives an
    integer group delay.
    """
    rate = factor * fs_hz
    width = (fs_hz - 2 * band_hz) / (rate / 2)
    ntaps, beta = signal.kaiserord(atten_db, width)
    ntaps |= 1
    return signal.firwin(ntaps, fs_hz / 2, window=("kaiser", beta), fs=rate) * factor


def _fold(fir: np.ndarray, sos: np.ndarray, factor: int) -> tuple[np.ndarray, int]:
    """Fold "upsample by L, ``fir``, ``sos``, keep every L-th sample" into sections at fs.

    Each section's denominator, with poles p, is multiplied out to a polynomial in
    z^-L: ``(1 - p z^-1) * sum_{m<L} p^m z^-m = 1 - p^L z^-L`` (exact, no root finding).
    The chain is then FIR(z) / A(z^L), and by the noble identity "upsample, FIR G,
    keep every L-th sample starting at r" is the FIR made of every L-th tap of G from
    tap r, and A(z^L) before the decimation is A(w) after it. So the whole chain is
    one IIR at the input rate with poles p^L: the same output, without running
    anything at L*fs.

    The double zero of the 0.4 Hz high-pass at DC is kept exact: rounding in the
    long numerator would otherwise leave a leak at DC that the poles near 1 amplify.
    Dropping the division remainder removes only that leak (and, for L > 2, the
    interpolator's residual images aliased onto DC, around 1e-12).

    Returns
    -------
    sos : ndarray
        Sections at the input rate.
    advance : int
        Output samples to drop at the start (the interpolator's delay at fs).
    """
    g, poles = fir, []
    for section in sos:
        b, a = section[:3], section[3:]
        p = np.roots(a)
        fill = np.real(np.convolve(*(pi ** np.arange(factor) for pi in p)))
        g = np.convolve(g, np.convolve(b, fill))
        poles.append(p**factor)
    delay = (len(fir) - 1) // 2
    phase = g[delay % factor::factor]
    kept = np.flatnonzero(np.abs(phase) > 1e-13 * np.abs(phase).max())
    advance = delay // factor - int(kept[0])  # exact-zero leading taps are a delay
    phase = phase[kept[0]:kept[-1] + 1]
    # polynomial in u = 1/w: divide by (1 - u)^2, the high-pass double zero at DC
    quotient, _ = np.polydiv(phase[::-1], [1.0, -2.0, 1.0])
    zeros = np.concatenate([np.roots(quotient[::-1]), [1.0, 1.0]])
    poles = np.concatenate(poles)
    # equal numbers of zeros and poles; the surplus sits at the origin
    zeros = np.concatenate([zeros, np.zeros(max(0, poles.size - zeros.size))])
    poles = np.concatenate([poles, np.zeros(max(0, zeros.size - poles.size))])
    return signal.zpk2sos(zeros, poles, quotient[-1]), advance


def weight(x, fs_hz: float, weighting: str | Weighting, config: dict) -> np.ndarray:
    """Weight ``x`` sampled at ``fs_hz`` by ``weighting`` ("Wk" or "Wd")."""
    return design_filter(weighting, fs_hz, config).apply(x)
