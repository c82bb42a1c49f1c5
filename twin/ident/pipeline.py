"""A recording to responses and to a fit in one call each: what ``twin ident frf`` and
``twin ident fit`` do, for the command line, scripts and the benchmark's workers."""

from __future__ import annotations

from pathlib import Path

from twin import params as params_mod
from twin.errors import InputError


def estimate_file(path: str | Path, cfg: dict, params: params_mod.Params):
    """Read a stepped-sine recording and estimate its responses, one per experiment.

    Parameters
    ----------
    path : str or Path
        Interchange CSV with ``t, f1, f2, cabin_ax..az`` (and ``sledge_ax..gz``: the
        sledge's measured motion is then an input of the model).
    cfg : dict
        The identification settings (``twin.ident.config.load_config``).
    params : Params
        The starting set: its slowest mode sets the settle time when ``[detect]
        settle_s`` is ``"auto"``.

    Returns
    -------
    (list of Response, list of str)
        The responses and the estimate's warnings (steps left out or shortened, ...).
    """
    from twin.ident.correlation import estimate
    from twin.ident.records import read

    data = read(path)
    target = None
    if cfg["detect"]["settle_s"] == "auto":
        from twin.ident.settle import target_settle_s
        target = target_settle_s(params, cfg["plan"])
    notes: list[str] = []
    responses = estimate(data.f1, data.f2, data.Y, data.fs_hz, cfg["detect"], data.source,
                         sledge=data.sledge, notes=notes, settle_target_s=target)
    return responses, notes


def fit_and_judge(responses, params: params_mod.Params, cfg: dict, tied: str | None = None):
    """Fit eq. (5) to the responses and judge the result by the adopt rules.

    Returns
    -------
    (FitResult, dict)
        The fit, and ``{"usable": bool, "reasons": [...]}`` (``config/ident.toml``
        [adopt]: chi2/dof, interval widths, modes within their search bands).
    """
    from twin.ident.fit import fit
    from twin.ident.usability import verdict

    result = fit(responses, params, cfg["fit"], tied=tied)
    return result, verdict(result.to_dict(), params, cfg)


def identify_file(path: str | Path, params: params_mod.Params | None = None,
                  config: str | Path | None = None) -> dict:
    """Estimate and fit from a recording: the object ``twin ident fit --json`` prints
    (the fit's ``to_dict()`` with ``usable`` and ``unusable_reasons``), or
    ``{"error": message}`` when the recording cannot be identified (a bad file, no
    steps)."""
    from twin.ident.config import load_config

    cfg = load_config(config)
    params = params if params is not None else params_mod.load()
    try:
        responses, _ = estimate_file(path, cfg, params)  # its notes come with the fit's
        result, verdict = fit_and_judge(responses, params, cfg)
    except InputError as exc:
        return {"error": str(exc)}
    return {**result.to_dict(), "usable": verdict["usable"],
            "unusable_reasons": verdict["reasons"]}
