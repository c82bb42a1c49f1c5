"""Confidence intervals of the gray-box fit (eq. 5): the sandwich covariance of the log
parameters and the warnings the intervals call for."""

from __future__ import annotations

import numpy as np
from scipy import linalg, stats

from twin.ident.peaks import vertex_grad as _vertex_grad


def covariance(Jd, Jc, peaks, responses, w, n_d, chi2, dof, wc, cfg):
    """Sandwich covariance of the log parameters and whether it was scaled.

    ``A^-1 J_e' J_e A^-1`` with A = J'J of all rows and J_e = J_d + T' J_c: the peak
    constraints reuse the same data, so they are folded back onto the data noise and
    their information is not counted twice (see :mod:`twin.ident.fit`). When the data
    chi2 exceeds its ``chi2_quantile`` quantile for ``dof`` the covariance is scaled by
    chi2 / dof, never down.
    """
    T = np.zeros((len(peaks), n_d))
    offsets, pos = [], 0
    for r in responses:
        offsets.append((pos, r.G.shape))
        pos += 2 * r.G.size
    for row, p in enumerate(peaks):
        r = responses[p.response]
        start, shape = offsets[p.response]
        idx = slice(p.index - 1, p.index + 2)
        g3 = r.G[idx, p.channel]
        se3 = np.sqrt(2) / w[p.response][idx, p.channel]
        grad = _vertex_grad(r.f_hz[idx], np.log(np.abs(g3)))
        for q, i in enumerate(range(p.index - 1, p.index + 2)):
            flat = i * shape[1] + p.channel
            # d log|G| / d(Re, Im) times the size of one unit of weighted residual (se/sqrt 2)
            scale = grad[q] * se3[q] / np.sqrt(2) / abs(g3[q]) ** 2 * wc / p.sigma_hz
            T[row, start + flat] = scale * g3[q].real
            T[row, start + r.G.size + flat] = scale * g3[q].imag
    J = np.vstack([Jd, Jc])
    Ainv = linalg.pinvh(J.T @ J)
    Je = Jd + T.T @ Jc
    cov = Ainv @ (Je.T @ Je) @ Ainv
    scaled = bool(dof > 0 and chi2 > stats.chi2.ppf(cfg["chi2_quantile"], dof))
    if scaled:
        cov = cov * chi2 / dof
    return cov, scaled


def interval_warnings(out_names, values, ci, names, corr, cfg) -> list[str]:
    """Warnings on intervals too wide (``warn_rel_ci``) and parameters too correlated
    (``warn_correlation``) to tell apart."""
    notes = []
    for nm in out_names:
        lo, hi = ci[nm]
        if not (values[nm] > 0 and np.isfinite(lo) and np.isfinite(hi)):
            notes.append(f"{nm} not identified: 95 % interval [{lo:.3g}, {hi:.3g}]")
            continue
        half = (hi - lo) / 2 / values[nm]
        if half > cfg["warn_rel_ci"]:
            notes.append(f"{nm} poorly identified: 95 % interval +-{half:.0%}")
    n = len(names)
    for i in range(n):
        for j in range(i + 1, n):
            if abs(corr[i, j]) > cfg["warn_correlation"]:
                notes.append(f"{names[i]} and {names[j]} poorly separated: correlation "
                             f"{corr[i, j]:+.3f} (a direction in between is poorly identified)")
    return notes
