"""A linearity check from repeated sweeps of one actuator at two amplitudes.

A linear plant has one response G(f) at every amplitude. Per common frequency the
complex ratio r = G_hi / G_lo is estimated over the three cabin IMU axes (weighted least
squares, r = sum w conj(G_lo) G_hi / sum w |G_lo|^2, w = 1 / (se_hi^2 + se_lo^2)), with
its standard error from the responses' own (per-period spread). |r| - 1 and arg r are
reported with their standard errors. The test of r = 1 per frequency is Hotelling's
T^2 = |r - 1|^2 / (se_r^2 / 2): the standard errors come from a few periods each (nu =
periods - 1 degrees of freedom, the fewer of the two sweeps), so T^2 (nu - 1) / (2 nu)
is F(2, nu - 1) distributed, not chi2(2); each step's p-value is turned into its chi2(2)
equivalent and the sum over the frequencies (2 degrees of freedom each) tests them all:
below the ``linearity_significance`` level of [fit] the plant is called measurably
nonlinear.
"""

from __future__ import annotations

import numpy as np
from scipy import stats


def _ratio(g_hi, se_hi, g_lo, se_lo):
    w = 1.0 / (se_hi ** 2 + se_lo ** 2)
    den = np.sum(w * np.abs(g_lo) ** 2)
    r = np.sum(w * np.conj(g_lo) * g_hi) / den
    var = np.sum(w ** 2 * np.abs(g_lo) ** 2 * (se_hi ** 2 + abs(r) ** 2 * se_lo ** 2)) / den ** 2
    return r, float(np.sqrt(var))


def linearity(responses, cfg: dict) -> dict:
    """Compare every pair of experiments of one actuator at different amplitudes.

    Parameters
    ----------
    responses : list of Response
        From :func:`twin.ident.correlation.estimate` (one per experiment).
    cfg : dict
        The [fit] section of ``config/ident.toml`` (``linearity_significance``,
        ``linearity_f_rtol``, ``stderr_floor_rel``).

    Returns
    -------
    dict
        ``{"pairs": [...], "linear": bool or None, "warnings": [...]}``; per pair the
        actuator, both experiments and amplitudes (N, higher first), ``f_hz``,
        ``gain_change`` = |G_hi/G_lo| - 1 and ``gain_change_se``, ``phase_rad`` =
        arg(G_hi/G_lo) and ``phase_se_rad``, ``chi2``, ``dof``, ``p_value``, ``linear``.
        ``linear`` is None when no actuator has two amplitudes.
    """
    pairs, notes = [], []
    for i, hi in enumerate(responses):
        for lo in responses[i + 1:]:
            if hi.actuator != lo.actuator or np.isnan(hi.amplitude_N) or \
                    np.isnan(lo.amplitude_N) or hi.amplitude_N == lo.amplitude_N:
                continue
            a, b = (hi, lo) if hi.amplitude_N > lo.amplitude_N else (lo, hi)
            rows = _compare(a, b, cfg)
            if rows is not None:
                pairs.append(rows)
    for p in pairs:
        if not p["linear"]:
            k = int(np.argmax(np.abs(p["gain_change"])))
            notes.append(
                f"actuator {p['actuator']}: the responses at {p['amplitude_N'][0]:.4g} N and "
                f"{p['amplitude_N'][1]:.4g} N differ beyond their standard errors (chi2 "
                f"{p['chi2']:.4g} for {p['dof']} dof, p = {p['p_value']:.2g}): the plant is "
                f"measurably nonlinear (|G_hi/G_lo| - 1 = {p['gain_change'][k]:+.2%} at "
                f"{p['f_hz'][k]:.4g} Hz); a linear model fitted to both is a compromise")
    linear = None if not pairs else all(p["linear"] for p in pairs)
    return {"pairs": pairs, "linear": linear, "warnings": notes}


def _compare(hi, lo, cfg):
    floor = cfg["stderr_floor_rel"]
    f, gc, gse, ph, pse = [], [], [], [], []
    chi2 = 0.0
    for i, fh in enumerate(hi.f_hz):
        j = int(np.argmin(np.abs(lo.f_hz - fh)))
        if abs(lo.f_hz[j] - fh) > cfg["linearity_f_rtol"] * fh:
            continue
        se_h = np.maximum(hi.stderr[i], floor * np.abs(hi.G[i]))
        se_l = np.maximum(lo.stderr[j], floor * np.abs(lo.G[j]))
        r, se = _ratio(hi.G[i], se_h, lo.G[j], se_l)
        f.append(float(fh))
        gc.append(float(abs(r) - 1))
        gse.append(se / np.sqrt(2))
        ph.append(float(np.angle(r)))
        pse.append(se / np.sqrt(2) / abs(r))
        t2 = float(abs(r - 1) ** 2 / (se ** 2 / 2))
        nu = int(min(hi.n_periods[i], lo.n_periods[j])) - 1
        p_step = (stats.f.sf(t2 * (nu - 1) / (2 * nu), 2, nu - 1) if nu >= 2
                  else stats.chi2.sf(t2, 2))
        chi2 += float(stats.chi2.isf(max(p_step, 1e-300), 2))
    if not f:
        return None
    dof = 2 * len(f)
    p = float(stats.chi2.sf(chi2, dof))
    return {"actuator": hi.actuator, "experiments": [hi.experiment, lo.experiment],
            "amplitude_N": [hi.amplitude_N, lo.amplitude_N], "f_hz": f,
            "gain_change": gc, "gain_change_se": gse, "phase_rad": ph, "phase_se_rad": pse,
            "chi2": chi2, "dof": dof, "p_value": p,
            "linear": bool(p >= cfg["linearity_significance"])}
