"""``parameter_error``: the twin's own parameters re-fitted, the ones the identification
can re-fit: the bearing's stiffness c_j and damping d_j (eq. 5, 6; Table 1's identified
set) and the frame-and-cabin's inertial parameters (mass m_bc, centre of gravity C_bc,
principal moments I_bc; Table 1), listed in ``config/gap.toml [parameter_error]``.

The change a parameter makes is the linear twin's (eq. 5) rebuilt with it moved, run on
the recording's inputs, less the twin's own run: exact for the bearing, and for the
inertial parameters to the order of the linearization. Not every parameter is seen
apart from the others in every recording: at rest the frame and cabin only turn about
B_s, so their mass, the centre of gravity's x and z and the moments enter through the
inertia about B_s and the static moment m_bc r_Cbc together. The re-fit therefore
selects: forward, the parameter that lowers the excess most joins, while it lowers it by
at least ``min_gain`` (noise-floor units, the ranking's price of a parameter) and keeps
at least ``min_separable`` of its effect outside what the ones already in can make.
Every parameter's identifiability is reported: re-fitted (with its standard error),
not needed, or not separable from the ones that were.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.gap.candidate import Candidate, Fit
from twin.gap.linear_twin import LinearTwin
from twin.gap.problem import CABIN, Problem
from twin.model.car import CarModel

BEARING = ("bearing.c_Nm_per_rad", "bearing.d_Nms_per_rad")
AXIS_NAMES = ("alpha", "beta", "gamma")


@dataclass
class Entry:
    """One re-fittable parameter entry: its name (``section.key[i]``), its value in the
    twin, and the plausible error the selection measures its effect by (SI)."""

    name: str
    twin: float
    scale: float
    relative: bool


def entries(prob: Problem) -> list[Entry]:
    """The re-fittable entries of ``[parameter_error]``, vectors expanded per index."""
    cfg = prob.settings["parameter_error"]
    out = []
    for keys, relative, scale in ((cfg["relative"], True, cfg["relative_scale"]),
                                  (cfg["absolute_m"], False, cfg["absolute_scale_m"])):
        for key in keys:
            value = prob.params[key]
            names = ([f"{key}[{i}]" for i in range(len(value))] if np.ndim(value)
                     else [key])
            for name in names:
                twin = prob.params.entry(name)
                out.append(Entry(name, twin, abs(twin) * scale if relative else scale,
                                 relative))
    return out


def _run(prob: Problem, changes: dict[str, float]) -> np.ndarray:
    """The problem's linear twin, rebuilt with ``changes``, on the recording's inputs."""
    lin = LinearTwin(CarModel(prob.params.shifted(changes), "twin"), prob.lin.dt_s,
                     prob.lin.outputs)
    return lin.run(prob.du).Y


def _base_run(prob: Problem) -> np.ndarray:
    cache = prob.__dict__.setdefault("_refit_base", {})
    if id(prob.lin) not in cache:
        cache[id(prob.lin)] = prob.lin.run(prob.du).Y
    return cache[id(prob.lin)]


def change(prob: Problem, changes: dict[str, float]) -> np.ndarray:
    """The band-passed change (n, outputs) the parameter ``changes`` (SI) make."""
    if not changes:
        return np.zeros((prob.n, len(prob.lin.outputs)))[:, CABIN]
    return prob.bandpass(_run(prob, changes) - _base_run(prob))[:, CABIN]


def sensitivities(prob: Problem) -> tuple[list[Entry], list[np.ndarray]]:
    """Each entry's change for its plausible error (a finite difference of 1/100 of
    it, scaled up), per linear twin in use (cabin IMU or P0 outputs)."""
    cache = prob.__dict__.setdefault("_refit_sens", {})
    if id(prob.lin) not in cache:
        ents = entries(prob)
        cache[id(prob.lin)] = (ents, [100.0 * change(prob, {e.name: e.scale / 100.0})
                                      for e in ents])
    return cache[id(prob.lin)]


def _separable(J: np.ndarray, j: int, chosen: list[int]) -> float:
    """The share of column j's norm outside the span of the chosen columns."""
    norm = np.linalg.norm(J[:, j])
    if not chosen or norm == 0:
        return 1.0 if norm > 0 else 0.0
    Q, _ = np.linalg.qr(J[:, chosen])
    own = J[:, j] - Q @ (Q.T @ J[:, j])
    return float(np.linalg.norm(own) / norm)


def _pick(J: np.ndarray, r: np.ndarray, chosen: list[int], cfg: dict
          ) -> tuple[int, float] | None:
    """The column of ``J`` that closes most of ``r`` beyond the ``chosen`` ones, keeping
    ``min_separable`` of its norm outside their span, and the excess it closes (the
    weighted vector's sum of squares over its length is the mean energy ratio)."""
    if chosen:
        Q, _ = np.linalg.qr(J[:, chosen])
        own = J - Q @ (Q.T @ J)  # each column's part outside the chosen span
        left = r - Q @ (Q.T @ r)
    else:
        own, left = J, r
    own_norm = np.linalg.norm(own, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        closes = np.where(own_norm > 0, (own.T @ left) ** 2 / own_norm ** 2, 0.0)
    ok = own_norm >= cfg["min_separable"] * np.linalg.norm(J, axis=0)
    ok[chosen] = False
    if not ok.any():
        return None
    j = int(np.argmax(np.where(ok, closes, -1.0)))
    return j, float(closes[j]) / len(r)


def select(J: np.ndarray, r: np.ndarray, cfg: dict, refit=None
           ) -> tuple[list[int], list[float], np.ndarray, np.ndarray]:
    """Forward selection of columns of ``J`` (weighted, in plausible-error units) for
    the residual ``r``: the column :func:`_pick` finds joins while the excess it closes
    after ``refit(trial, theta) -> (theta, residual)`` of the chosen columns (default:
    linear least squares on ``J``) is ``min_gain`` or more. Returns the chosen indices,
    the excess each closed when it joined, their theta and the residual left."""
    if refit is None:
        r0 = r

        def refit(trial, theta):
            th, *_ = np.linalg.lstsq(J[:, trial], r0, rcond=None)
            return th, r0 - J[:, trial] @ th

    chosen: list[int] = []
    gains: list[float] = []
    theta = np.zeros(0)
    while len(chosen) < cfg["max_params"]:
        pick = _pick(J, r, chosen, cfg)
        if pick is None or pick[1] < cfg["min_gain"]:
            break
        trial = chosen + [pick[0]]
        th, r_new = refit(trial, np.append(theta, 0.0))
        gain = float(r @ r - r_new @ r_new) / len(r)
        if gain < cfg["min_gain"]:
            break
        chosen, theta, r = trial, th, r_new
        gains.append(gain)
    return chosen, gains, theta, r


class ParameterError(Candidate):
    """The twin's own parameters re-fitted (the module docstring): the entries the data
    ask for and can tell apart, moved by ``changes`` (SI); the others reported as not
    needed or not separable."""

    name = "parameter_error"
    n_params = 0  # as many as selected
    input_side = True

    def redo(self, prob, params):
        return change(prob, {k: v["change"] for k, v in params["changes"].items()
                             if v["identifiable"]})

    def fit(self, prob, mask):
        """Forward selection with each step's gain measured after a Gauss-Newton fit of
        the chosen entries with the twin rebuilt (the sensitivities are the twin's own:
        a 15 % error is far enough from them that the linear gains mislead)."""
        cfg = prob.settings["parameter_error"]
        rows = prob.rows(mask)
        ents, sens = sensitivities(prob)
        J = np.column_stack([prob.weighted_residual(None, rows, target=prob.sensed(s))
                             for s in sens])
        chosen, gains, theta, r = select(
            J, prob.weighted_residual(None, rows), cfg,
            lambda trial, th: _gauss_newton(prob, rows, [ents[j] for j in trial],
                                            J[:, trial], th, cfg["refine"]))
        changes = _changes([ents[j] for j in chosen], theta)
        dy = change(prob, changes)
        stderr = _stderr(J[:, chosen], r) if chosen else np.zeros(0)
        params = _report(ents, J, chosen, gains, changes, stderr, cfg)
        return Fit(self.name, params, len(chosen), dy)

    def signature(self, prob, fit):
        p = fit.params
        parts = [_describe(name, ch) for name, ch in p["changes"].items()
                 if ch["identifiable"]]
        out = ["re-fitted " + (", ".join(parts) if parts else "nothing")]
        unseen = [f"{_label(n)} ({why})" for n, why in p["identifiability"].items()
                  if why.startswith("not separable")]
        if unseen:
            out.append("not told apart by this recording: " + "; ".join(unseen))
        return out


def _changes(ents: list[Entry], theta: np.ndarray) -> dict[str, float]:
    return {e.name: float(t * e.scale) for e, t in zip(ents, theta, strict=True)}


def _gauss_newton(prob: Problem, rows: np.ndarray, ents: list[Entry], A: np.ndarray,
                  theta: np.ndarray, steps: int) -> tuple[np.ndarray, np.ndarray]:
    """theta (plausible-error units) of ``ents`` after up to ``steps`` Gauss-Newton steps
    with the fixed sensitivities ``A``, each residual with the twin rebuilt; and the
    residual there. A step is halved until it lowers the cost inside ``max_change_scales``
    plausible errors with a twin that builds and stays finite; none that does ends it."""
    bound = prob.settings["parameter_error"]["max_change_scales"]

    def residual(th):
        if not np.all(np.abs(th) <= bound):  # NaN included
            return None
        res = prob.weighted_residual(change(prob, _changes(ents, th)), rows)
        return res if np.all(np.isfinite(res)) else None

    res = residual(theta)
    for _ in range(steps):
        step, *_ = np.linalg.lstsq(A, res, rcond=None)
        if not np.max(np.abs(step)) >= 1e-4:  # converged (or a NaN step)
            break
        for _halving in range(4):
            trial = residual(theta + step)
            if trial is not None and trial @ trial < res @ res:
                break
            step = step / 2
        else:
            break
        theta, res = theta + step, trial
    return theta, res


def _describe(name: str, ch: dict) -> str:
    if ch["rel_change"] is not None:
        return (f"{_label(name)} {100 * ch['rel_change']:+.2f} % "
                f"(+-{100 * ch['stderr'] / abs(ch['twin']):.2f})")
    return f"{_label(name)} {1e3 * ch['change']:+.1f} mm (+-{1e3 * ch['stderr']:.1f})"


def _label(name: str) -> str:
    short = {"bearing.c_Nm_per_rad": "c", "bearing.d_Nms_per_rad": "d",
             "bodies.frame_cabin.mass_kg": "m_bc", "bodies.frame_cabin.inertia_kgm2": "I_bc",
             "geometry.Bs_to_Cbc_m": "C_bc"}
    key, _, idx = name.partition("[")
    base = short.get(key, key)
    if not idx:
        return base
    i = int(idx[:-1])
    return f"{base}_{AXIS_NAMES[i]}" if key in BEARING else f"{base}_{'xyz'[i]}"


def _stderr(A: np.ndarray, res: np.ndarray) -> np.ndarray:
    """Standard errors (plausible-error units) of the selected columns, with the
    residual's own scatter: the band-passed residual is coloured, so these are lower
    bounds (each row is not an independent sample)."""
    dof = max(len(res) - A.shape[1], 1)
    s2 = float(res @ res) / dof
    cov = np.linalg.pinv(A.T @ A) * s2
    return np.sqrt(np.clip(np.diag(cov), 0.0, None))


def _report(ents, J, chosen, gains, changes, stderr, cfg) -> dict:
    out: dict = {"changes": {}, "identifiability": {}}
    for k, e in enumerate(ents):
        if k in chosen:
            i = chosen.index(k)
            ch = changes[e.name]
            out["changes"][e.name] = {
                "twin": e.twin, "fitted": e.twin + ch, "change": ch,
                "rel_change": ch / abs(e.twin) if e.relative else None,
                "stderr": float(stderr[i] * e.scale), "identifiable": True}
            out["identifiability"][e.name] = f"re-fitted: closes {gains[i]:.3g} of the excess"
            continue
        others = [j for j in chosen if j != k]
        share = _separable(J, k, others)
        out["identifiability"][e.name] = (
            f"not separable from {', '.join(_label(ents[j].name) for j in chosen)}: "
            f"{100 * share:.1f} % of its effect is its own" if share < cfg["min_separable"]
            else "not needed")
    for key, label in zip(BEARING, ("c", "d"), strict=True):
        rel = [out["changes"].get(f"{key}[{i}]", {}).get("rel_change") or 0.0
               for i in range(3)]
        twin = [e.twin for e in ents if e.name.startswith(key + "[")]
        out[f"{label}_rel_change"] = rel
        if len(twin) == 3:
            out[key.split(".")[1]] = [t * (1 + r) for t, r in zip(twin, rel, strict=True)]
    return out
