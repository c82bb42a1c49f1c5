"""The sim-to-real gap diagnosis of one recording: where the gap lies, which candidate
effect explains it on held-out experiments, and how far it shrinks with it.

1. The twin runs on the recording's measured inputs; the residual is band-passed and
   weighted by its noise floor (:class:`~twin.gap.problem.Problem`).
2. :mod:`twin.gap.locate` maps the excess over the floor.
3. Every candidate (:mod:`twin.gap.effects`) is fitted on all experiments; the
   ``screen`` best of them (and ``parameter_error``, the explanation every other must
   beat) are fitted again with each experiment group held out in turn, and scored on
   the group they did not see. The score is the held-out excess left, plus
   ``penalty_per_param`` (in the same noise-floor units) per parameter.
4. Verdict: ``none`` when the held-out excess is within ``none_excess`` of the floor;
   the best candidate when it closes at least ``min_shrink`` of the excess and its
   parameters lie in their physical range (:mod:`twin.gap.physical`); one closing
   ``clear_shrink`` stands alone, below that it is weighed against the best pair of the
   ``pair_screen`` best, fitted jointly (each re-fitted with the other's change out);
   else ``unexplained``, described by the largest cell of the gap map and a black-box
   model of what is missing (:mod:`twin.gap.blackbox`). After a winner the diagnosis
   looks for a second effect in what is left, the ``pair_screen`` best each fitted
   jointly with it; the best is kept only where it lowers the excess of every held-out
   group by more than ``min_fold_gain`` plus its parameters' price, in its physical
   range.

A recording much longer than ``fit_span_s`` is fitted on the span holding the most
experiments (:mod:`twin.gap.span`) and the effects found are carried over the whole.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from twin.gap import locate
from twin.gap.blackbox import describe_missing
from twin.gap.data import AXES, GapData
from twin.gap.effects import CANDIDATES, Fit, accel_change
from twin.gap.physical import out_of_range
from twin.gap.problem import Excess, Problem
from twin.gap.settings import load_settings
from twin.gap.span import fit_span, sliced
from twin.interchange import true_runs
from twin.model import layout as L
from twin.params import Params

SCHEMA = "multi-twin.gap.v1"


@dataclass
class Ranked:
    """One candidate's result: its fit on everything, and its held-out score."""

    effect: str
    fit: Fit
    held_out_dy: np.ndarray  # (n, 6): each group's change from the fit that did not see it
    before: Excess
    after: Excess
    in_sample: Excess
    score: float
    folds: list[dict] = field(default_factory=list)

    @property
    def shrink(self) -> float:
        """The share of the held-out excess over the floor that the effect closes."""
        b = self.before.ratio
        return float(np.clip(1.0 - max(self.after.ratio, 0.0) / b, -10.0, 1.0)) if b > 0 \
            else 0.0


@dataclass
class Diagnosis:
    """The result of :func:`diagnose`; :meth:`to_dict` is the ``--json`` object."""

    payload: dict

    @property
    def verdict(self) -> str:
        return self.payload["verdict"]

    @property
    def found(self) -> list[str]:
        return self.payload["found"]

    def to_dict(self) -> dict:
        return self.payload


def _held_out(prob: Problem, name: str) -> tuple[np.ndarray, list[dict]]:
    cand = CANDIDATES[name]
    dy = np.zeros((prob.n, 6))
    folds = []
    for mask in prob.folds:
        train = prob.scored & ~mask
        fit = cand.fit(prob, train)
        dy[mask] = fit.dy_bp[mask]
        b, a = prob.excess(None, mask), prob.excess(fit.dy_bp, mask)
        folds.append({"held_out": _group_name(prob, mask), "params": fit.params,
                      "excess_before": b.ratio, "excess_after": a.ratio})
    return dy, folds


def _group_name(prob: Problem, mask: np.ndarray) -> str:
    k = int(np.flatnonzero(mask)[0])
    for s in prob.segments:
        if s.start <= k < s.stop and s.kind != "rest":
            return s.group
    return f"{k / prob.fs_hz:.1f} s on"


def rank(prob: Problem, exclude: tuple[str, ...] = ()) -> list[Ranked]:
    """Every candidate but ``exclude`` fitted, the best screened ones held out; best
    first (candidates without a held-out check follow, by their in-sample fit)."""
    cfg = prob.settings["ranking"]
    fits = {name: c.fit(prob, prob.scored) for name, c in CANDIDATES.items()
            if name not in exclude}
    in_sample = {name: prob.excess(f.dy_bp, prob.scored) for name, f in fits.items()}
    order = sorted(fits, key=lambda n: in_sample[n].ratio)
    checked = [n for n in order if n != "parameter_error"][:cfg["screen"]]
    if "parameter_error" in fits:
        checked.append("parameter_error")
    before = prob.excess(None, prob.scored)
    out = []
    for name in checked:
        dy, folds = _held_out(prob, name)
        after = prob.excess(dy, prob.scored)
        score = max(after.ratio, 0.0) + cfg["penalty_per_param"] * fits[name].n_params
        out.append(Ranked(name, fits[name], dy, before, after, in_sample[name], score, folds))
    out.sort(key=lambda r: r.score)
    for name in order:
        if name not in checked:
            out.append(Ranked(name, fits[name], fits[name].dy_bp, before, in_sample[name],
                              in_sample[name], float("inf")))
    return out


def _set_context(prob: Problem, residual: np.ndarray, fits: list[Fit]) -> None:
    """What the effects already found mean for the next fit: the residual they leave,
    the change they make to P0's motion (a structural mode feels it), and, for an effect
    of the IMU itself, how it reads every other change (sensed) while the found effects
    on the car's motion shift what a sensor effect acts on."""
    sensor = [(f, CANDIDATES[f.effect].transform(prob, f.params)) for f in fits]
    sensor = [(f, t) for f, t in sensor if t is not None]
    prob.sense = sensor[0][1] if sensor else None
    car = [f for f in fits if all(f is not g for g, _ in sensor)]
    prob.pred_shift = sum((f.dy_bp for f in car), np.zeros((1, 6)))
    prob.accel_shift = sum((accel_change(prob, f) for f in car), np.zeros((1, 3)))
    shifts = [CANDIDATES[f.effect].motion_change(prob, f.params) for f in car]
    shifts = [d for d in shifts if d is not None]
    prob.motion_shift = sum(shifts[1:], shifts[0]) if shifts else None
    # a sensor effect's own part: what it does to the twin's prediction alone (its fit's
    # change, made on the shifted prediction, holds the car effects' sensed change too)
    own = [t(prob.predicted_bp) - prob.predicted_bp for _, t in sensor]
    prob.target = residual - sum(car_f.dy_bp for car_f in car) - sum(own, np.zeros((1, 6)))


def _physical(prob: Problem, r: Ranked) -> bool:
    return not out_of_range(r.effect, r.fit.params, prob.settings)


def _accept(prob: Problem, best: Ranked | None) -> bool:
    """A first effect: the gap is over the floor, it closes ``min_shrink`` of the
    held-out excess, and its parameters could exist."""
    cfg = prob.settings["ranking"]
    return best is not None and best.before.ratio > cfg["none_excess"] \
        and best.shrink >= cfg["min_shrink"] and np.isfinite(best.score) \
        and _physical(prob, best)


def _significant(prob: Problem, r: Ranked) -> bool:
    """An effect found with another: on every held-out group it lowers the excess left
    by the other by more than ``min_fold_gain`` plus the price of its parameters, and
    its parameters could exist."""
    cfg = prob.settings["ranking"]
    need = cfg["min_fold_gain"] + cfg["penalty_per_param"] * r.fit.n_params
    return bool(r.folds) and _physical(prob, r) and all(
        f["excess_before"] - f["excess_after"] > need for f in r.folds)


def _pair_shrink(prob: Problem, pair: list[Ranked]) -> tuple[float, float]:
    """(score, shrink) of effects fitted jointly, on the excess held out."""
    cfg = prob.settings["ranking"]
    _set_context(prob, prob.residual_bp, [])
    before = prob.excess(None, prob.scored)
    after = prob.excess(sum(r.held_out_dy for r in pair), prob.scored)
    score = max(after.ratio, 0.0) + cfg["penalty_per_param"] * sum(
        r.fit.n_params for r in pair)
    return score, 1.0 - max(after.ratio, 0.0) / before.ratio if before.ratio > 0 else 0.0


def _best_joint(prob: Problem, residual: np.ndarray, trials: list[list[Ranked]]
                ) -> list[Ranked] | None:
    """Of sets of effects, the one that fits best jointly in-sample (one back-fit round
    each), back-fitted and held out in full."""
    scored = []
    for trial in trials:
        trial = list(trial)
        _backfit(prob, residual, trial, hold_out=False, rounds=1)
        scored.append((_pair_shrink(prob, trial)[0], trial))
    if not scored:
        return None
    best = min(scored, key=lambda p: p[0])[1]
    _backfit(prob, residual, best)
    return best


def _first(prob: Problem, residual: np.ndarray, ranking: list[Ranked]) -> list[Ranked]:
    """The first effect, or a pair fitted jointly: a single effect that closes
    ``clear_shrink`` of the held-out gap stands; below that, pairs of the
    ``pair_screen`` best candidates (held out or not) are fitted jointly, and the best
    pair is taken where its held-out score beats the single's by ``min_fold_gain``, each
    member significant in it (an effect that explains half of two effects alone is
    not their explanation)."""
    cfg = prob.settings["ranking"]
    single = ranking[0] if _accept(prob, ranking[0]) else None
    if single is not None and single.shrink >= cfg["clear_shrink"]:
        return [single]
    if ranking[0].before.ratio <= cfg["none_excess"]:
        return []
    pair = _best_pair(prob, residual, ranking)
    if pair is not None:
        score, shrink = _pair_shrink(prob, pair)
        ok = all(_significant(prob, r) for r in pair) and shrink >= cfg["min_shrink"]
        if ok and (single is None or score < single.score - cfg["min_fold_gain"]):
            return pair
    return [single] if single is not None else []


def _best_pair(prob: Problem, residual: np.ndarray, ranking: list[Ranked]
               ) -> list[Ranked] | None:
    """The pair of the ``pair_screen`` best candidates in physical range (by held-out
    score, then in-sample) that fits best jointly in-sample, then held out."""
    pool = [r for r in ranking if _physical(prob, r)][:prob.settings["ranking"]["pair_screen"]]
    return _best_joint(prob, residual, [[pool[i], pool[j]] for i in range(len(pool))
                                        for j in range(i + 1, len(pool))])


def diagnose(data: GapData, params: Params, settings: dict | None = None) -> Diagnosis:
    """Diagnose the gap between the twin and one recording (see the module docstring)."""
    t_start = time.perf_counter()
    settings = settings or load_settings()
    full = Problem(data, params, settings)
    before = full.excess(None, full.scored)
    span = fit_span(full)
    prob = full if span is None else sliced(full, *span)
    rounds: list[list[Ranked]] = []
    found: list[Ranked] = []
    if before.ratio > settings["ranking"]["none_excess"]:
        rounds, found = _search(prob)
        if span is not None:
            found = _carried(full, found)
    _set_context(full, full.residual_bp, [])
    payload = _report(full, before, rounds, found, prob)
    payload["fit_span_s"] = None if span is None else [s / full.fs_hz for s in span]
    payload["elapsed_s"] = time.perf_counter() - t_start
    from twin.jsonsafe import json_safe
    return Diagnosis(json_safe(payload))


def _search(prob: Problem) -> tuple[list[list[Ranked]], list[Ranked]]:
    """The rankings of each round and the effects found (steps 3 and 4 of the module
    docstring)."""
    cfg = prob.settings["ranking"]
    residual = prob.residual_bp
    ranking = rank(prob)
    rounds = [ranking]
    found = _first(prob, residual, ranking)
    while found and len(found) < cfg["max_effects"]:
        _set_context(prob, residual, [r.fit for r in found])
        if prob.excess(None, prob.scored).ratio <= cfg["second_excess"]:
            break
        nxt = rank(prob, exclude=tuple(r.effect for r in found))
        rounds.append(nxt)
        # the next effect is chosen fitted jointly with those found: alone, on what a
        # first effect fitted by itself has left, a re-fit with many parameters can
        # stand in for the first effect's own error
        pool = [r for r in nxt if np.isfinite(r.score) and _significant(prob, r)]
        joint = _best_joint(prob, residual, [[*found, r] for r in
                                             pool[:cfg["pair_screen"]]])
        if joint is None or not all(_significant(prob, r) for r in joint):
            break  # those found stand as they were fitted
        found = joint
    _set_context(prob, residual, [])
    return rounds, found


def _carried(full: Problem, found: list[Ranked]) -> list[Ranked]:
    """The effects fitted on a span, carried over the whole recording: each one's
    change with the others' in place, as after a back-fit."""
    fits = [Fit(r.effect, r.fit.params, r.fit.n_params,
                CANDIDATES[r.effect].redo(full, r.fit.params)) for r in found]
    out = []
    for k, r in enumerate(found):
        _set_context(full, full.residual_bp, [f for j, f in enumerate(fits) if j != k])
        dy = CANDIDATES[r.effect].redo(full, r.fit.params)
        fit = Fit(r.effect, r.fit.params, r.fit.n_params, dy)
        out.append(Ranked(r.effect, fit, dy, full.excess(None, full.scored),
                          full.excess(dy, full.scored), full.excess(dy, full.scored),
                          r.score, r.folds))
    _set_context(full, full.residual_bp, [])
    return out


def _backfit(prob: Problem, residual: np.ndarray, found: list[Ranked],
             hold_out: bool = True, rounds: int | None = None) -> None:
    """Fit each found effect again with the others' changes taken out, in turn
    (``rounds``, default ``backfit_rounds`` times), then (``hold_out``) hold each out
    again the same way."""
    fits = [r.fit for r in found]

    def others(k):
        _set_context(prob, residual, [f for j, f in enumerate(fits) if j != k])

    for _ in range(prob.settings["ranking"]["backfit_rounds"] if rounds is None else rounds):
        for k, r in enumerate(found):
            others(k)
            fits[k] = CANDIDATES[r.effect].fit(prob, prob.scored)
    for k, r in enumerate(found):
        others(k)
        dy, folds = _held_out(prob, r.effect) if hold_out else (fits[k].dy_bp, [])
        found[k] = Ranked(r.effect, fits[k], dy, r.before, prob.excess(dy, prob.scored),
                          prob.excess(fits[k].dy_bp, prob.scored), r.score, folds)


def _report(prob: Problem, before: Excess, rounds: list[list[Ranked]],
            found: list[Ranked], fit_prob: Problem) -> dict:
    s = prob.settings
    cfg = s["ranking"]
    residual = prob.residual_bp
    held_out_dy = sum((r.held_out_dy for r in found), np.zeros_like(residual))
    after_res = residual - held_out_dy
    emap = locate.gap_map(prob, residual)
    emap_after = locate.gap_map(prob, after_res)
    where = locate.where_cells(prob, emap, s["report"]["where_cells"])
    after = prob.excess(held_out_dy, prob.scored)
    if before.ratio <= cfg["none_excess"]:
        verdict, description = "none", (
            f"the residual is at the noise floor (excess {before.ratio:.3f} of it)")
    elif found:
        verdict = "+".join(r.effect for r in found)
        description = "; ".join(f"{r.effect}: " + "; ".join(
            CANDIDATES[r.effect].signature(prob, r.fit)) for r in found)
    else:
        verdict = "unexplained"
        top = where[0] if where else None
        description = ("no candidate closes the gap; it lies mostly "
                       + (f"on {top['axis']} in {top['f_lo_hz']:.3g}-{top['f_hi_hz']:.3g} Hz"
                          f" ({100 * top['share']:.0f} % of the excess)" if top else
                          "nowhere in particular"))
        missing = _missing(fit_prob)
        description += "; " + missing["sentence"]
    if verdict != "unexplained":
        missing = None
    ranking = [_ranked_dict(fit_prob, r) for r in (rounds[0] if rounds else [])]
    detect = _detect_config()
    return {
        "schema": SCHEMA, "source": prob.data.source, "car": prob.data.car,
        "duration_s": prob.data.duration_s, "fs_hz": prob.fs_hz,
        "filled": _filled(prob),
        "verdict": verdict, "found": [r.effect for r in found],
        "found_params": {r.effect: r.fit.params for r in found},
        "description": description,
        "where": where,
        "missing": missing,
        "map": {"axes": list(AXES), "bands_hz": prob.bands.tolist(),
                "share": locate.shares(emap).tolist(),
                "share_after": locate.shares(emap_after).tolist(),
                "excess": emap.tolist(), "excess_after": emap_after.tolist()},
        "ranking": ranking,
        "rounds": [[_ranked_dict(fit_prob, r) for r in rnd] for rnd in rounds[1:]],
        "noise_floor": before.floor,
        "gap": _gap_figures(prob, before, after, held_out_dy, where, emap, emap_after),
        "segments": locate.segment_shares(prob, residual),
        "steps": locate.step_mismatch(prob, residual, detect),
        "conditions": locate.conditions(prob, residual),
        "signals": _signals(prob, held_out_dy),
        "units": {"gap": "noise-weighted NRMSE of the band-passed cabin IMU residual",
                  "excess": "residual energy over the noise floor's, minus 1",
                  "map.excess": "excess power over the axis's floor in the analysis band"},
    }


def _missing(prob: Problem) -> dict:
    """A black-box model of the residual from the measured inputs (the two actuator
    forces and the travel acceleration): what no candidate explains, as poles."""
    travel = prob.run.U[:, L.U_TRAVEL_ACC]
    inputs = np.column_stack([prob.forces_bp, prob.bandpass(travel - np.median(travel))])
    an = prob.settings["analysis"]
    return describe_missing(inputs, ("f1", "f2", "travel_acc"), prob.residual_bp,
                            prob.weights, prob.fs_hz, prob.scored,
                            (an["f_lo_hz"], an["f_hi_hz"]),
                            prob.settings["blackbox"]).to_dict()


def _filled(prob: Problem) -> dict:
    """The short gaps put back in the recording, and what their settling cost."""
    filled = prob.data.filled
    return {"gaps": len(true_runs(filled)[0]), "samples": int(filled.sum()),
            "left_out_s": float(prob.left_out.sum() / prob.fs_hz)}


def _ranked_dict(prob: Problem, r: Ranked) -> dict:
    evidence = list(CANDIDATES[r.effect].signature(prob, r.fit))
    evidence.append(f"in-sample: excess {r.before.ratio:.3g} -> {r.in_sample.ratio:.3g}")
    for f in r.folds:
        evidence.append(f"held out {f['held_out']}: excess {f['excess_before']:.3g} -> "
                        f"{f['excess_after']:.3g}")
    if not r.folds:
        evidence.append("not held out: screened out by its in-sample fit")
    return {"effect": r.effect, "params": r.fit.params, "n_params": r.fit.n_params,
            "gap_before": r.before.gap, "gap_after": r.after.gap, "shrink": r.shrink,
            "excess_before": r.before.ratio, "excess_after": r.after.ratio,
            "score": r.score if np.isfinite(r.score) else None, "held_out": bool(r.folds),
            "evidence": evidence}


def _nrmse(prob: Problem, res: np.ndarray) -> dict[str, float]:
    m = prob.scored
    sig = np.sqrt((prob.measured_bp[m] ** 2).mean(axis=0))
    err = np.sqrt((res[m] ** 2).mean(axis=0))
    return {a: float(e / s) if s > 0 else None for a, e, s in zip(AXES, err, sig, strict=True)}


def _gap_figures(prob, before: Excess, after: Excess, dy, where, emap, emap_after) -> dict:
    res = prob.residual_bp
    out = {"before": before.gap, "after": after.gap, "excess_before": before.ratio,
           "excess_after": after.ratio, "nrmse_before": _nrmse(prob, res),
           "nrmse_after": _nrmse(prob, res - dy)}
    if where:
        a = AXES.index(where[0]["axis"])
        lo, hi = where[0]["f_lo_hz"], where[0]["f_hi_hz"]
        band = (prob.bands[:, 0] >= lo - 1e-9) & (prob.bands[:, 1] <= hi + 1e-9)
        out["band"] = {"axis": where[0]["axis"], "f_lo_hz": lo, "f_hi_hz": hi,
                       "excess_before": float(emap[a, band].sum()),
                       "excess_after": float(emap_after[a, band].sum())}
    out.update(_a95(prob, dy))
    return out


def _a95(prob: Problem, dy: np.ndarray) -> dict:
    """ISO 18738-1 A95 (peak-to-peak, m/s^2) per axis of the measured, the twin's and the
    twin-plus-effect cabin acceleration (all band-passed alike): over every experiment
    scored (``a95_*``), and over the rides alone as a ride-quality meter rates them
    (``ride_a95_*``, when there are rides)."""
    from twin.comfort.config import load_config
    from twin.comfort.report import analyse
    from twin.comfort.sources import CabinSignals
    cfg = load_config()
    signals = {"measured": prob.measured_bp, "twin": prob.predicted_bp,
               "after": prob.predicted_bp + dy}
    margin = int(round(1.0 * prob.fs_hz))
    spans = {"": [(prob.start, prob.n)],
             "ride_": [(max(s.start - margin, 0), min(s.stop + margin, prob.n))
                       for s in prob.segments if s.kind == "ride" and s.start >= prob.start]}
    out: dict = {}
    for prefix, parts in spans.items():
        if not parts:
            continue
        values = {}
        for name, x in signals.items():
            per = []
            for a, b in parts:
                rep = analyse(CabinSignals(x[a:b, 0], x[a:b, 1], x[a:b, 2], prob.fs_hz,
                                           a / prob.fs_hz, prob.data.source, "gap"),
                              cfg, "off").to_dict()
                per.append([rep[ax]["a95_pkpk"] for ax in "xyz"])
            values[name] = np.mean(per, axis=0)
        m = values["measured"]
        out[f"{prefix}a95_measured_m_s2"] = dict(zip("xyz", m.tolist(), strict=True))
        out[f"{prefix}a95_twin_m_s2"] = dict(zip("xyz", values["twin"].tolist(), strict=True))
        out[f"{prefix}a95_after_m_s2"] = dict(zip("xyz", values["after"].tolist(),
                                                  strict=True))
        for key, name in (("error_before", "twin"), ("error_after", "after")):
            out[f"{prefix}a95_{key}"] = dict(zip("xyz", (np.abs(values[name] - m) / m).tolist(),
                                                 strict=True))
    return out


def _signals(prob: Problem, dy: np.ndarray) -> dict:
    """Measured, twin and twin-plus-effect of the axis with the largest held-out gap,
    over a window around its largest excess, decimated for display."""
    s = prob.settings["report"]
    res = prob.residual_bp
    e = (res ** 2 * prob.weights)[prob.start:]
    axis = int(np.argmax(e.sum(axis=0)))
    w = int(round(s["signal_window_s"] * prob.fs_hz))
    energy = np.convolve(e[:, axis], np.ones(w), "valid") if len(e) > w else e[:, axis]
    a = prob.start + int(np.argmax(energy)) if len(e) > w else prob.start
    b = min(a + w, prob.n)
    sl = slice(a, b, max(1, (b - a) // s["signal_points"]))
    t = prob.data.t_s[sl] - prob.data.t_s[0]
    return {"axis": AXES[axis], "t_s": t.tolist(),
            "measured": prob.measured_bp[sl, axis].tolist(),
            "twin": prob.predicted_bp[sl, axis].tolist(),
            "twin_plus_effect": (prob.predicted_bp[sl, axis] + dy[sl, axis]).tolist(),
            "note": "band-passed to the analysis band; twin_plus_effect with the change "
                    "each experiment got from the fit that did not see it"}


def _detect_config() -> dict:
    from twin.ident.config import load_config
    return load_config()["detect"]
