"""Natural frequencies as points to be met (paper, section 4): peaks picked from the
measured responses.

For every mode of the starting model the channel where that mode dominates is chosen,
the measured peak is picked there by a parabola through log|G| at the three grid points
around the maximum, and the model's peak is picked by the *same* rule on the same three
points, so the constraint is met exactly at the true parameters on noise-free data.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.ident.correlation import CHANNELS, Response


def vertex(x: np.ndarray, y: np.ndarray) -> float:
    """Abscissa of the parabola's vertex through three points."""
    a, b, _ = np.polyfit(x, y, 2)
    return -b / (2 * a)


def vertex_grad(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    h = 1e-6
    return np.array([(vertex(x, y + h * e) - vertex(x, y - h * e)) / (2 * h)
                     for e in np.eye(3)])


@dataclass
class Peak:
    """A natural frequency picked from a measured response, as a point to be met."""

    mode: int
    actuator: int
    channel: int
    index: int          # grid index of the maximum; the parabola uses index - 1 .. + 1
    f_hz: float
    sigma_hz: float
    response: int = 0   # index of the Response (experiment) it was picked from


def _source(responses: list[Response], a: int, f_hz: float, search_rel: float):
    """The experiment of actuator ``a`` to pick a peak near ``f_hz`` from: the one with
    the most points in the band, the largest amplitude among equals."""
    best, key = None, None
    for i, r in enumerate(responses):
        if r.actuator != a:
            continue
        n = int(np.sum(np.abs(r.f_hz - f_hz) <= search_rel * f_hz))
        amp = 0.0 if np.isnan(r.amplitude_N) else r.amplitude_N
        if key is None or (n, amp) > key:
            best, key = i, (n, amp)
    return best


def pick_peaks(responses: list[Response], model, c, d, search_rel: float, weights=None):
    """Peaks of the measured responses near the starting model's modes.

    ``weights`` (per response, sqrt(2) / se) sets the picks' standard errors; default
    from the responses' own standard errors.
    """
    acts = sorted({r.actuator for r in responses})
    peaks, notes = [], []
    for j, (m, (a, o)) in enumerate(zip(model.modes(c, d),
                                        model.dominant_channels(c, d, acts), strict=True)):
        ri = _source(responses, a, m.f_hz, search_rel)
        r = responses[ri]
        mag = np.abs(r.G[:, o])
        band = np.flatnonzero(np.abs(r.f_hz - m.f_hz) <= search_rel * m.f_hz)
        if band.size == 0:
            notes.append(f"mode {j + 1} ({m.f_hz:.3g} Hz): no measured point within "
                         f"{search_rel:.0%}: not used as a constraint")
            continue
        i = int(band[np.argmax(mag[band])])
        if i == 0 or i == len(mag) - 1 or not (mag[i] > mag[i - 1] and mag[i] > mag[i + 1]):
            notes.append(f"mode {j + 1} ({m.f_hz:.3g} Hz): no peak in f{a} -> {CHANNELS[o]} "
                         "near it: not used as a constraint")
            continue
        x = r.f_hz[i - 1:i + 2]
        if np.any(np.abs(x - m.f_hz) > search_rel * m.f_hz):
            # a parabola through a step far off (a gap in the grid) puts the "peak"
            # anywhere in between: 5.6, 6.0 and 10.8 Hz gave 9.9 Hz for a 5.5 Hz mode
            notes.append(f"mode {j + 1} ({m.f_hz:.3g} Hz): the steps around its peak in "
                         f"f{a} -> {CHANNELS[o]} ({x[0]:.3g}, {x[1]:.3g}, {x[2]:.3g} Hz) "
                         f"are not all within {search_rel:.0%}: not used as a constraint")
            continue
        f = vertex(x, np.log(mag[i - 1:i + 2]))
        g = vertex_grad(x, np.log(mag[i - 1:i + 2]))
        # log|G| of a point with circular complex error se has standard error se/(|G| sqrt 2)
        se = (r.stderr[:, o] if weights is None
              else np.sqrt(2) / weights[ri][:, o])[i - 1:i + 2]
        sig = np.sqrt(np.sum((g * se / (mag[i - 1:i + 2] * np.sqrt(2))) ** 2))
        peaks.append(Peak(j, a, o, i, float(f), float(max(sig, 1e-12)), ri))
    return peaks, notes
