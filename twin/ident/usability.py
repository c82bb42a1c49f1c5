"""Whether a fit may be put into force: the fit's own diagnostics, read as a verdict.

A fit can converge and still say it is unusable: a weighted misfit far above its noise
(the model does not describe the data; its values are then a compromise, not the car's),
95 % intervals wider than the values (the data do not pin them down), or a mode that
ended outside the band the peak search looked in (the fit has wandered to a different
car). Adopting such a set moves the twin away from the car, so :func:`judge` lists every
such reason and the caller (``twin ident fit``, the server's adopt) refuses unless forced.

Works on :meth:`twin.ident.fit.FitResult.to_dict` and the starting set's natural
frequencies only, so the CLI, the server and a test read the same verdict.
"""

from __future__ import annotations

import math


def judge(fit: dict, start_modes_hz: list[float], adopt_cfg: dict,
          peak_search_rel: float) -> dict:
    """The verdict on one fit.

    Parameters
    ----------
    fit : dict
        ``FitResult.to_dict()`` (``chi2_per_dof``, ``params``, ``ci95``, ``modes``).
    start_modes_hz : list of float
        Natural frequencies of the starting set, lowest first: the fit's modes come
        matched to them in this order (:func:`twin.ident.fit._match`).
    adopt_cfg : dict
        The [adopt] section of ``config/ident.toml``.
    peak_search_rel : float
        The fit's own search band ([fit] ``peak_search_rel``).

    Returns
    -------
    dict ``{"usable": bool, "reasons": [str, ...]}`` (reasons empty when usable).
    """
    reasons = []
    chi2 = fit.get("chi2_per_dof")
    limit = adopt_cfg["max_chi2_per_dof"]
    if chi2 is None or not math.isfinite(chi2) or chi2 > limit:
        reasons.append(f"chi2/dof {_g(chi2)} is above {limit:g}: the model does not "
                       "describe the measured responses")
    rel = adopt_cfg["max_ci_half_width_rel"]
    for name, value in (fit.get("params") or {}).items():
        lo, hi = (fit.get("ci95", {}).get(name) or (None, None))
        if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in (value, lo, hi)):
            reasons.append(f"{name}: no finite 95 % interval")
            continue
        half = (hi - lo) / 2
        if half > rel * abs(value):
            reasons.append(f"{name}: 95 % interval [{lo:.4g}, {hi:.4g}] is wider than "
                           f"{'the value' if rel == 1 else f'{rel:g} x the value'} "
                           f"{value:.4g}")
    modes = fit.get("modes") or []
    if len(modes) < len(start_modes_hz):
        reasons.append(f"{len(start_modes_hz) - len(modes)} of {len(start_modes_hz)} modes "
                       "overdamped at the fitted values")
    else:
        for j, (m, f0) in enumerate(zip(modes, start_modes_hz, strict=False)):
            f = m.get("f_hz")
            if f is None or not math.isfinite(f) or abs(f - f0) > peak_search_rel * f0:
                reasons.append(f"mode {j + 1} moved from {f0:.4g} Hz to {_g(f)} Hz, outside "
                               f"the fit's search band of +-{peak_search_rel:.0%}")
    return {"usable": not reasons, "reasons": reasons}


def verdict(fit: dict, params, cfg: dict) -> dict:
    """:func:`judge` of a fit (its ``to_dict()``) against the starting set ``params``, by
    the rules of an identification config ``cfg`` (``[adopt]``, ``[fit]``)."""
    return judge(fit, start_modes_hz(params), cfg["adopt"], cfg["fit"]["peak_search_rel"])


def start_modes_hz(params) -> list[float]:
    """The starting set's natural frequencies: its own linearization, the one the fit
    starts from."""
    from twin.model.car import CarModel
    from twin.model.linear import linearize

    return [float(m.f_hz) for m in linearize(CarModel(params, "twin")).modes()]


def _g(x) -> str:
    return "none" if x is None else f"{x:.4g}"
