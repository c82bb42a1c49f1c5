"""The settle time a step needs: decay time constants of the slowest mode of eq. (5)."""

from __future__ import annotations

import functools

from twin.ident.plan import slowest_time_constant_s


def target_settle_s(params=None, plan_cfg: dict | None = None) -> float:
    """``settle_time_constants`` ([plan]) times 1 / (zeta omega) of the slowest-decaying
    mode of the twin's linearization (eq. 5) for a parameter set, s.

    Parameters
    ----------
    params : Params, optional
        The starting parameter set (default ``config/multi_rottweil.toml``).
    plan_cfg : dict, optional
        The [plan] section (default ``config/ident.toml``).
    """
    if params is None and plan_cfg is None:
        return _default_target_s()
    from twin import params as params_mod
    from twin.ident.config import load_config
    from twin.model.car import CarModel
    from twin.model.linear import linearize

    if params is None:
        params = params_mod.load()
    plan_cfg = load_config()["plan"] if plan_cfg is None else plan_cfg
    tau = slowest_time_constant_s(linearize(CarModel(params, "twin")).modes())
    return plan_cfg["settle_time_constants"] * tau


@functools.lru_cache(maxsize=1)
def _default_target_s() -> float:
    from twin.ident.config import load_config
    return target_settle_s(None, load_config()["plan"])


def min_settle_s(detect_cfg: dict) -> float:
    """The detector's fixed settle skip, s: what a plan must settle at least (0 with
    ``settle_s = "auto"``, where the detector takes what the steps allow)."""
    v = detect_cfg["settle_s"]
    return 0.0 if v == "auto" else float(v)
