"""Where the gap lies: per axis and frequency band, per experiment, per stepped-sine
step, and against the operating conditions.

Every place gets the share of the residual's *excess* over the noise floor it holds
(noise-floor units per channel, so m/s^2 and rad/s channels add up); the shares of one
view sum to 1 over the places with an excess.
"""

from __future__ import annotations

import numpy as np

from twin.errors import InputError
from twin.gap import spectra
from twin.gap.data import AXES
from twin.gap.problem import Problem


def gap_map(prob: Problem, residual_bp: np.ndarray) -> np.ndarray:
    """(6, nb) excess power of each axis and band over its noise floor, in units of the
    axis's floor in the whole analysis band (0 where at or below the floor)."""
    seg = residual_bp[prob.start:]
    f, S = spectra.psd(seg, prob.fs_hz, prob.settings["noise"]["nperseg"])
    power = spectra.band_power(f, S, prob.bands)  # (nb, 6)
    h = np.abs(spectra.sos_response(prob.bandpass.sos, f, prob.fs_hz)) ** 2
    floor = spectra.band_power(f, prob.noise_S * h[:, None], prob.bands)
    return (np.maximum(power - floor, 0.0) / prob.noise_var).T


def shares(x: np.ndarray) -> np.ndarray:
    x = np.maximum(np.asarray(x, float), 0.0)
    total = x.sum()
    return x / total if total > 0 else np.zeros_like(x)


def where_cells(prob: Problem, excess_map: np.ndarray, n_cells: int) -> list[dict]:
    """The largest cells of a gap map, largest first."""
    s = shares(excess_map)
    order = np.argsort(s, axis=None)[::-1][:n_cells]
    out = []
    for flat in order:
        a, b = np.unravel_index(flat, s.shape)
        if s[a, b] <= 0:
            break
        out.append({"axis": AXES[a], "f_lo_hz": float(prob.bands[b, 0]),
                    "f_hi_hz": float(prob.bands[b, 1]), "share": float(s[a, b])})
    return out


def sample_excess(prob: Problem, residual_bp: np.ndarray) -> np.ndarray:
    """(n,) per sample: the noise-weighted residual energy over all six channels minus
    its expectation at the floor (6)."""
    return (residual_bp ** 2 * prob.weights).sum(axis=1) - residual_bp.shape[1]


def segment_shares(prob: Problem, residual_bp: np.ndarray) -> list[dict]:
    e = sample_excess(prob, residual_bp)
    rows = []
    for s in prob.segments:
        a, b = max(s.start, prob.start), min(s.stop, prob.n)
        rows.append(max(float(e[a:b].sum()), 0.0) if b > a else 0.0)
    sh = shares(rows)
    return [{"label": s.label, "kind": s.kind, "group": s.group,
             "t0_s": s.start / prob.fs_hz, "t1_s": s.stop / prob.fs_hz, "share": float(v)}
            for s, v in zip(prob.segments, sh, strict=True)]


def _share_rows(e: np.ndarray, parts: list[tuple[str, np.ndarray]], fs_hz: float
                ) -> list[dict]:
    """Each part's (label, sample mask) share of the positive excess, and its length."""
    parts = [(label, m) for label, m in parts if m.any()]
    sh = shares([max(float(e[m].sum()), 0.0) for _, m in parts])
    return [{"label": label, "share": float(v), "seconds": float(m.sum() / fs_hz)}
            for (label, m), v in zip(parts, sh, strict=True)]


def _binned(values, edges, labels) -> list[tuple[str, np.ndarray]]:
    idx = np.digitize(values, edges[1:-1])
    return [(label, idx == k) for k, label in enumerate(labels)]


def conditions(prob: Problem, residual_bp: np.ndarray) -> dict[str, list[dict]]:
    """Shares of the excess against excitation amplitude, actuator, travel speed and
    travel position."""
    fs = prob.fs_hz
    e = sample_excess(prob, residual_bp)[prob.start:]
    data = prob.data.slice(prob.start, prob.n)
    exciting = np.zeros(prob.n, dtype=bool)
    act = np.zeros(prob.n, dtype=int)
    amp = np.zeros(prob.n)
    for s in prob.segments:
        if s.kind == "excitation":
            exciting[s.start:s.stop] = True
            act[s.start:s.stop] = s.actuator
            amp[s.start:s.stop] = round(s.amplitude_N)
    exciting, act, amp = exciting[prob.start:], act[prob.start:], amp[prob.start:]
    out = {"actuator": _share_rows(e, [(f"actuator {v}", exciting & (act == v))
                                       for v in (1, 2)], fs),
           "amplitude": _share_rows(e, [(f"{a:.0f} N", exciting & (amp == a))
                                        for a in sorted(set(amp[exciting]))], fs)}
    speed = np.abs(data.travel[:, 1])
    out["speed"] = _share_rows(e, _binned(speed, [0, 0.01, 0.5, 1.0, np.inf],
                                          ["standing", "0.01-0.5 m/s", "0.5-1 m/s",
                                           "above 1 m/s"]), fs)
    s = data.travel[:, 0]
    if np.ptp(s) > 1.0:
        edges = np.linspace(s.min(), s.max() + 1e-9, 6)
        labels = [f"{a:.1f}-{b:.1f} m" for a, b in zip(edges[:-1], edges[1:], strict=True)]
        out["position"] = _share_rows(e, _binned(s, edges, labels), fs)
    return out


def step_mismatch(prob: Problem, residual_bp: np.ndarray, detect_cfg: dict) -> list[dict]:
    """Per stepped-sine step: the residual's response over the measured one at the step
    frequency (accelerometer axes), and its significance: the residual's phasor over
    its standard error from the per-period spread."""
    from twin.ident.correlation import correlate, find_windows
    cfg = dict(detect_cfg, settle_s=prob.settings["steps"]["settle_s"],
               min_periods=prob.settings["steps"]["min_periods"])
    f = prob.forces
    try:
        windows = find_windows(f[:, 0], f[:, 1], prob.fs_hz, cfg, prob.data.source)
    except InputError:
        return []
    out = []
    for w in windows:
        if w.start < prob.start:
            continue
        sl = slice(w.start, w.stop)
        Y = np.column_stack([residual_bp[sl, 0:3], prob.measured_bp[sl, 0:3]])
        c = correlate(f[sl, w.actuator - 1], Y, prob.fs_hz, w.f_hz, w.n_periods)
        G_r, G_m, se = c["G"][:3], c["G"][3:], c["stderr"][:3]
        k = int(np.argmax(np.abs(G_r) / np.where(se > 0, se, np.inf)))
        out.append({"actuator": w.actuator, "f_hz": float(w.f_hz),
                    "amplitude_N": float(w.amplitude_N), "t0_s": w.start / prob.fs_hz,
                    "axis": AXES[k],
                    "mismatch": float(np.linalg.norm(G_r) / max(np.linalg.norm(G_m), 1e-30)),
                    "z": float(abs(G_r[k]) / se[k]) if se[k] > 0 else float("inf")})
    return out
