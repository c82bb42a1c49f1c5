"""Gray-box fit of the bearing's stiffness and damping to measured frequency responses.

The model is the linear model of eq. (5): ``M_lin q'' + D q' + K q = B_lin u + G S`` with
``K = K_gravity + diag(c)`` and ``D = diag(d)``, both actuator forces u as measured and
the sledge's motion S as a base excitation (:mod:`twin.ident.response_model`; without a
sledge IMU S = 0); M_lin, B_lin, the gravity terms that
eq. (6) drops and the output matrices of the cabin IMU come from one linearization of the
nonlinear model (:func:`twin.model.linear.linearize`), never retyped. The cabin IMU reads
specific force, so its response has the g-tilt terms (C_q ~ g): the fit uses the IMU's
output model, not the kinematic acceleration of P_0. The equilibrium moves with c: a 30 %
change of c changes K_gravity by < 2 N m/rad (< 1e-5 of c) but turns M_lin and the IMU's
output matrices by ~3e-4, which near the modes is many standard errors of a good
measurement; so :func:`fit` linearizes again at the result and refits until the
linearization stops moving (config [fit] ``relinearize``).

Each cost evaluation is a batched 3 x 3 solve over the frequencies; the Jacobian is
analytic (dZ^-1 = -Z^-1 dZ Z^-1). Parameters are fitted in logarithms. Residuals are the
real and imaginary parts of (H - G) over the standard error of each point (complex
modulus se; each part has variance se^2 / 2).

Natural frequencies as constraints (paper, section 4: "points to be met"): picked by
:func:`twin.ident.peaks.pick_peaks`; the model's peak is picked by the same rule on the
same three points of its prediction. The constraint residual is their difference over
the pick's own standard error (times ``constraint_weight``), so it is met exactly at the
true parameters on noise-free data and is a statistically weighted point on noisy data.
A first stage fits c alone to the picked frequencies (a start robust to a 30 % wrong
guess).

Confidence intervals: covariance from the Jacobian at the optimum by the sandwich rule
``A^-1 J_e' J_e A^-1`` (A = J'J of all rows; J_e = J_d + T' J_c folds the constraints,
which reuse the same data, back onto the data noise, so that information is not counted
twice). Rule for scaling: when the weighted data chi2 exceeds its ``chi2_quantile``
quantile for n - p degrees of freedom, the weights understate the misfit (model error or
optimistic standard errors) and the covariance is multiplied by chi2 / (n - p); it is
never scaled down. The recording's timebase is known only to ``clock_rate_ppm`` (a
rate error e of the data-acquisition clock puts every frequency off by e, c by 2 e and d
by e, which no misfit shows: 20 ppm moved c by 0.005 %, 4 standard errors of c_beta on
the benchmark's recordings); that is added to the covariance. Intervals are symmetric in
log parameters, so they stay positive.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
from scipy import optimize, stats

from twin import params as params_mod
from twin.errors import InputError
from twin.ident.correlation import CHANNELS, Response
from twin.ident.intervals import covariance, interval_warnings
from twin.ident.linearity import linearity
from twin.ident.peaks import Peak, pick_peaks
from twin.ident.peaks import vertex as _vertex
from twin.ident.peaks import vertex_grad as _vertex_grad
from twin.ident.response_model import C_KEY, D_KEY, Mode, ResponseModel

PARAM_NAMES = ("c_alpha", "c_beta", "c_gamma", "d_alpha", "d_beta", "d_gamma")
__all__ = ["C_KEY", "D_KEY", "PARAM_NAMES", "FitResult", "Mode", "Peak", "ResponseModel",
           "fit", "pick_peaks"]


# ---- parameterizations ----------------------------------------------------------------------
def _param_map(tied: str | None, M: np.ndarray):
    """log [c, d] = A theta[:k] + b; names of theta; k."""
    if tied is None:
        return np.eye(6), np.zeros(6), list(PARAM_NAMES)
    A = np.zeros((6, 4))
    A[:3, :3] = np.eye(3)
    A[3:, :3] = 0.5 * np.eye(3)
    A[3:, 3] = 1.0
    if tied == "sqrt":
        return A, np.zeros(6), ["c_alpha", "c_beta", "c_gamma", "kappa"]
    if tied == "zeta":
        b = np.concatenate([np.zeros(3), np.log(2.0) + 0.5 * np.log(np.diag(M))])
        return A, b, ["c_alpha", "c_beta", "c_gamma", "zeta"]
    raise InputError(f"fit: unknown tied form {tied!r} (use 'sqrt' or 'zeta')")


@dataclass
class FitResult:
    """What :func:`fit` found; :meth:`to_dict` is the ``twin ident fit --json`` object."""

    params: dict[str, float]
    ci95: dict[str, list[float]]
    names: list[str]                   # fitted coordinates (log)
    correlation: np.ndarray
    modes: list[Mode]
    cost: float                        # weighted data chi2
    dof: int
    covariance_scaled: bool
    peaks: list[dict]
    residuals: list[dict]
    warnings: list[str]
    tied: str | None
    extra: dict[str, float] = field(default_factory=dict)
    extra_ci95: dict[str, list[float]] = field(default_factory=dict)
    wall_s: float = 0.0
    model: ResponseModel | None = None
    c: np.ndarray | None = None
    d: np.ndarray | None = None
    linearity: dict = field(default_factory=dict)
    experiments: list[dict] = field(default_factory=list)

    def to_dict(self) -> dict:
        return {"params": self.params, "ci95": self.ci95,
                "modes": [{"f_hz": m.f_hz, "zeta": m.zeta} for m in self.modes],
                "cost": self.cost, "warnings": self.warnings,
                "tied": self.tied, "dof": self.dof, "chi2_per_dof": self.cost / max(self.dof, 1),
                "covariance_scaled": self.covariance_scaled,
                "correlation": {"names": self.names, "matrix": self.correlation.tolist()},
                "peaks": self.peaks, "residuals": self.residuals, "extra": self.extra,
                "extra_ci95": self.extra_ci95, "linearity": self.linearity,
                "experiments": self.experiments}


def fit(responses: list[Response], params: params_mod.Params, cfg: dict,
        tied: str | None = None, extra: tuple[str, ...] = (), verify: bool = True,
        model: ResponseModel | None = None) -> FitResult:
    """Fit c_alpha .. d_gamma (eq. 5) to all measured responses at once.

    The linearization (M_lin, B_lin, the IMU's output matrices) is taken at the static
    equilibrium of the parameter set, and that equilibrium moves with c: the car sags
    more on a softer bearing, which turns M_lin and the IMU's g-tilt and sensor axes by a
    few 1e-4 (Table 1 against c off by 10 to 30 %: up to 1.7e-3 of |H| near the modes),
    many times the standard error of a good measurement. So after the fit the model is
    linearized again at the fitted values and the fit repeated from there, up to
    ``relinearize`` times (config [fit]), until the linearization stops moving
    (``_RELIN_RTOL``); the result is the last fit's.

    Parameters
    ----------
    responses : list of Response
        From :func:`twin.ident.correlation.estimate`: one per experiment (one or both
        actuators, any amplitudes), cabin IMU axes. Where a response has them, the idle
        actuator's measured force and the sledge's motion (from its IMU) enter the model
        as inputs (:meth:`ResponseModel.drive`), and the standard errors are those of the
        response with them taken off (:meth:`ResponseModel.corrected_stderr`).
    params : Params
        Geometry and masses, and the starting values of c and d.
    cfg : dict
        The [fit] section of ``config/ident.toml``.
    tied : {None, "sqrt", "zeta"}
        One damping law for all three axes: ``d_i = kappa sqrt(c_i)`` (Table 1 has
        d / sqrt(c) = 2.375 on every axis) or ``d_i = 2 zeta sqrt(c_i M_ii)``.
    extra : tuple of str
        Further scalar positive parameter keys to fit (e.g. ``"bodies.frame_cabin.mass_kg"``);
        each evaluation then linearizes again (slower, numerical Jacobian).
    """
    t_start = time.perf_counter()
    # a measured sledge is a free one: linearized at its static pose on the rollers
    free = any(r.sledge_imu is not None for r in responses)
    model = model if model is not None else ResponseModel(params, sledge_free=free)
    res = _fit_once(responses, params, cfg, tied, extra, model)
    for _ in range(cfg["relinearize"]):
        upd = {C_KEY: res.c.tolist(), D_KEY: res.d.tolist(), **res.extra}
        upd = {k: v for k, v in upd.items() if k in params_mod.SCHEMA}
        at = params.replace(**upd)
        new = ResponseModel(at, sledge_free=model.sledge_free)
        moved = max(float(np.max(np.abs(getattr(new, nm) - getattr(model, nm)))
                          / np.max(np.abs(getattr(model, nm))))
                    for nm in ("M", "K_g", "B", "C_q", "C_qdd"))
        if moved < _RELIN_RTOL:
            break
        model = new
        res = _fit_once(responses, at, cfg, tied, extra, model)
    if verify and not extra:
        res.warnings += _verify_gravity(params, res.c, res.d, model)
    res.linearity = linearity(responses, cfg)
    res.experiments = [{"experiment": r.experiment, "actuator": r.actuator,
                        "amplitude_N": r.amplitude_N, "steps": len(r.f_hz),
                        "f_hz": [float(r.f_hz.min()), float(r.f_hz.max())],
                        "idle_force": r.idle is not None,
                        "sledge_motion": r.sledge_imu is not None} for r in responses]
    # the estimate's notes (steps left out, the sledge assumed at rest) come first
    seen = dict.fromkeys(n for r in responses for n in r.warnings)
    res.warnings = list(seen) + res.linearity["warnings"] + res.warnings
    res.wall_s = time.perf_counter() - t_start
    return res


_RELIN_RTOL = 1e-7  # linearization moved by less than this (relative): converged


def _fit_once(responses, params, cfg, tied, extra, model) -> FitResult:
    """One fit with one linearization (``model``), starting from ``params``' c and d."""
    t_start = time.perf_counter()
    if not responses:
        raise InputError("fit: no measured responses")
    for key in extra:
        if key not in params_mod.SCHEMA or params_mod.SCHEMA[key].kind != "float":
            raise InputError(f"fit: extra parameter {key!r} is not a scalar key of the set")
    c0, d0 = model.c0.copy(), model.d0.copy()
    A, b, names = _param_map(tied, model.M)
    k = A.shape[1]
    names = names + list(extra)
    notes: list[str] = []

    G = [r.G for r in responses]
    for r in responses:
        if not np.isfinite(r.stderr).all() or (r.stderr <= 0).any():
            raise InputError(f"fit: actuator {r.actuator}, experiment {r.experiment}: "
                             "standard errors must be finite and > 0 (need >= 2 periods "
                             "per step)")
    # the measured inputs besides the active force (idle force, sledge motion), per
    # newton of it, and the standard error of G once they are taken off (their noise
    # counts), at the start of this fit
    drives = [model.drive(r) for r in responses]
    se = [model.corrected_stderr(r, c0, d0) for r in responses]
    # a floor on the standard error: a spread over few periods can come out accidentally
    # tiny (or zero on noise-free data) and one point would then rule the fit
    w = [np.sqrt(2) / np.maximum(e, cfg["stderr_floor_rel"] * np.abs(r.G))
         for r, e in zip(responses, se, strict=True)]

    peaks, pnotes = pick_peaks(responses, model, c0, d0, cfg["peak_search_rel"], w)
    notes += pnotes
    wc = cfg["constraint_weight"]

    # stage 0: c from the picked peaks alone. First against the natural frequencies of
    # the modes (matched by shape: smooth in c, so robust from a 30 % wrong start), then
    # refined by the same vertex rule on the predicted response with each experiment's
    # measured inputs: a moving sledge and an answering idle drive shift a peak away
    # from the fixed-base natural frequency (a free sledge's 4.7 Hz peak of the 5.5 Hz
    # mode pulled c 27 % low at the start)
    ref_shapes = [m.shape for m in model.modes(c0, d0)]
    lc = np.log(c0)
    if len(peaks) >= 1:
        method = "lm" if len(peaks) >= 3 else "trf"

        def mode_res(lc):
            ms = _match(model.modes(np.exp(lc), d0), ref_shapes)
            # a mode gone overdamped at this trial c: as far off as a 100 % error
            return np.array([1.0 if ms[p.mode] is None else (ms[p.mode].f_hz - p.f_hz) / p.f_hz
                             for p in peaks])

        def peak_res(lc):
            return np.array([(_predicted_peak_hz(model, np.exp(lc), d0, responses, drives, p)
                              - p.f_hz) / p.f_hz for p in peaks])
        lc = optimize.least_squares(mode_res, lc, method=method).x
        with np.errstate(all="ignore"):  # a shift of a peak, not a new start: bounded
            refined = optimize.least_squares(peak_res, lc, method="trf",
                                             bounds=(lc - _PEAK_SHIFT_LOG, lc + _PEAK_SHIFT_LOG))
        if np.all(np.isfinite(refined.fun)) and \
                np.sum(refined.fun ** 2) < np.sum(peak_res(lc) ** 2):
            lc = refined.x
    log_d0 = np.log(d0) + 0.5 * (lc - np.log(c0))  # keep zeta as the start guessed it
    if tied is None:
        theta0 = np.concatenate([lc, log_d0])
    else:  # the damping law's one constant from the three starting dampings
        theta0 = np.append(lc, np.mean(log_d0 - b[3:] - 0.5 * lc))
    theta0 = np.concatenate([theta0, [np.log(params[key]) for key in extra]])

    models_cache: dict = {}

    def model_for(theta):
        if not extra:
            return model
        key = tuple(np.round(theta[k:], 12))
        if key not in models_cache:
            upd = {kk: float(np.exp(v)) for kk, v in zip(extra, theta[k:], strict=True)}
            models_cache.clear()
            models_cache[key] = ResponseModel(params.replace(**upd),
                                              sledge_free=model.sledge_free)
        return models_cache[key]

    def evaluate(theta, jac):
        lp = A @ theta[:k] + b
        c, d = np.exp(lp[:3]), np.exp(lp[3:])
        mdl = model_for(theta)
        res, J, pred = [], [], []
        for r, g, ww, (u, ue) in zip(responses, G, w, drives, strict=True):
            out = mdl.predict(c, d, r.f_hz, u, ue, jac=jac)
            Ha, dH = (out if jac else (out, None))
            pred.append(out)
            e = (Ha - g) * ww
            res.append(np.concatenate([e.real.ravel(), e.imag.ravel()]))
            if jac:
                dHa = np.einsum("pfo,pq->qfo", dH, A) * ww
                J.append(np.concatenate([dHa.real.reshape(k, -1), dHa.imag.reshape(k, -1)],
                                        axis=1).T)
        rc, Jc = [], []
        for p in peaks:
            r = responses[p.response]
            idx = slice(p.index - 1, p.index + 2)
            f3 = r.f_hz[idx]
            out = pred[p.response]
            H3 = (out[0] if jac else out)[idx, p.channel]
            L3 = np.log(np.abs(H3))
            rc.append(wc * (_vertex(f3, L3) - p.f_hz) / p.sigma_hz)
            if jac:
                dH3 = out[1][:, idx, p.channel]          # (6, 3)
                dL = (np.conj(H3) * dH3).real / np.abs(H3) ** 2
                Jc.append(wc / p.sigma_hz * (_vertex_grad(f3, L3) @ (dL.T @ A)))
        r_all = np.concatenate(res + [np.array(rc)])
        if not jac:
            return r_all
        return r_all, np.vstack(J), np.array(Jc).reshape(len(peaks), k)

    n_d = sum(2 * r.G.size for r in responses)
    if extra:
        sol = optimize.least_squares(lambda th: evaluate(th, False), theta0, method="trf",
                                     x_scale=1.0, max_nfev=cfg["max_nfev"], diff_step=1e-6)
    else:
        def jac_fun(th):
            _, Jd, Jc = evaluate(th, True)
            return np.vstack([Jd, Jc])
        sol = _least_squares_bounded_if_needed(lambda th: evaluate(th, False), theta0,
                                               jac_fun, cfg["max_nfev"] * 10)
        if sol.status == -99:
            notes.append(f"the data do not pin the parameters down: searched within a factor "
                         f"{np.exp(_SEARCH_LOG_RANGE):.0f} of the start")
    theta = sol.x
    r_all = sol.fun
    if extra:
        J = sol.jac
        Jd, Jc = J[:n_d, :k + len(extra)], J[n_d:]
    else:
        _, Jd, Jc = evaluate(theta, True)
    chi2 = float(np.sum(r_all[:n_d] ** 2))
    p_total = len(theta)
    dof = n_d - p_total
    cov, scaled = covariance(Jd, Jc, peaks, responses, w, n_d, chi2, dof, wc, cfg)
    # the timebase's rate error: frequencies off by a factor 1 + e move log c by 2 e and
    # log d by e (s^2 M + s D + K at s (1 + e)); an error the data cannot show
    v = np.linalg.lstsq(A, np.array([2.0, 2.0, 2.0, 1.0, 1.0, 1.0]), rcond=None)[0]
    v = np.concatenate([v, np.zeros(p_total - k)]) * cfg["clock_rate_ppm"] * 1e-6
    cov = cov + np.outer(v, v)
    if scaled:
        notes.append(f"chi2 {chi2:.4g} for {dof} degrees of freedom exceeds its "
                     f"{cfg['chi2_quantile']:.0%} quantile: covariance scaled by "
                     f"chi2/dof = {chi2 / dof:.3g} (model error or optimistic standard errors)")
    if dof <= 0:
        notes.append(f"{n_d} data for {p_total} parameters: no degrees of freedom left, the "
                     f"intervals rest on the standard errors alone")

    lp = A @ theta[:k] + b
    c, d = np.exp(lp[:3]), np.exp(lp[3:])
    Ae = np.zeros((6 + len(extra), p_total))
    Ae[:6, :k] = A
    Ae[6:, k:] = np.eye(len(extra))
    cov_out = Ae @ cov @ Ae.T
    z = stats.norm.ppf(0.5 + cfg["ci_level"] / 2)
    sd = np.sqrt(np.maximum(np.diag(cov_out), 0))
    lp_all = np.concatenate([lp, theta[k:]])
    out_names = list(PARAM_NAMES) + list(extra)
    values = dict(zip(out_names, np.exp(lp_all).tolist(), strict=True))
    # a log-interval wider than the float range is unbounded: its bound is inf, and
    # interval_warnings reports the parameter as not identified
    with np.errstate(over="ignore"):
        ci = {nm: [float(np.exp(v - z * s)), float(np.exp(v + z * s))]
              for nm, v, s in zip(out_names, lp_all, sd, strict=True)}
    sdt = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    corr = cov / np.outer(sdt, sdt)
    fmodel = model_for(theta)
    matched = _match(fmodel.modes(c, d), ref_shapes)
    modes = [m for m in matched if m is not None]
    if len(modes) < len(matched):
        notes.append(f"{len(matched) - len(modes)} mode(s) overdamped at the fitted values")
    notes += interval_warnings(out_names, values, ci, names, corr, cfg)
    peaks_out = []
    for p in peaks:
        r = responses[p.response]
        idx = slice(p.index - 1, p.index + 2)
        u, ue = drives[p.response]
        H3 = fmodel.predict(c, d, r.f_hz[idx], u[idx], ue[idx])[:, p.channel]
        fm = _vertex(r.f_hz[idx], np.log(np.abs(H3)))
        peaks_out.append({"mode": p.mode + 1, "actuator": p.actuator,
                          "experiment": r.experiment,
                          "channel": CHANNELS[p.channel], "f_measured_hz": p.f_hz,
                          "sigma_hz": p.sigma_hz, "f_model_hz": float(fm),
                          "f_natural_hz": None if matched[p.mode] is None
                          else matched[p.mode].f_hz})
        if abs(fm - p.f_hz) > 3 * p.sigma_hz:
            notes.append(f"mode {p.mode + 1}: fitted peak {fm:.4g} Hz misses the measured "
                         f"{p.f_hz:.4g} Hz by more than 3 sigma ({p.sigma_hz:.2g} Hz)")
    residuals = []
    pos = 0
    for r in responses:
        n = r.G.size
        re = r_all[pos:pos + n].reshape(r.G.shape)
        im = r_all[pos + n:pos + 2 * n].reshape(r.G.shape)
        pos += 2 * n
        for o, ch in enumerate(CHANNELS):
            residuals.append({"actuator": r.actuator, "experiment": r.experiment,
                              "amplitude_N": r.amplitude_N, "channel": ch,
                              "f_hz": r.f_hz.tolist(),
                              "normalized": (np.hypot(re[:, o], im[:, o]) / np.sqrt(2)).tolist()})
    extra_vals = {kk: values.pop(kk) for kk in extra}
    extra_ci = {kk: ci.pop(kk) for kk in extra}
    if tied:
        tv = float(np.exp(theta[3]))
        extra_vals[names[3]] = tv
        s3 = np.sqrt(max(cov[3, 3], 0))
        extra_ci[names[3]] = [float(tv * np.exp(-z * s3)), float(tv * np.exp(z * s3))]
    res = FitResult(values, ci, names, corr, modes, chi2, dof, scaled, peaks_out, residuals,
                    notes, tied, extra_vals, extra_ci, 0.0, fmodel, c, d)
    res.wall_s = time.perf_counter() - t_start
    return res


def _predicted_peak_hz(model, c, d, responses, drives, p: Peak) -> float:
    """The model's peak by the measured pick's rule: the vertex of the parabola through
    log|y| of the prediction at the pick's three steps."""
    idx = slice(p.index - 1, p.index + 2)
    r = responses[p.response]
    u, ue = drives[p.response]
    y3 = model.predict(c, d, r.f_hz[idx], u[idx], ue[idx])[:, p.channel]
    v = _vertex(r.f_hz[idx], np.log(np.abs(y3)))
    return v if np.isfinite(v) else np.inf


_PEAK_SHIFT_LOG = np.log(1.5)  # chosen: a free sledge moves a peak by 15 % (c by 30 %)
_SEARCH_LOG_RANGE = np.log(1e3)  # chosen: a fit that wanders farther has no data to go on


def _least_squares_bounded_if_needed(fun, theta0, jac, max_nfev):
    """Levenberg-Marquardt (fast, unbounded), and when it wanders off (few steps near one
    mode leave directions unconstrained: exp overflows, NaN) a bounded trust-region run
    within a factor ``exp(_SEARCH_LOG_RANGE)`` of the start; that one has status -99."""
    with np.errstate(over="ignore", invalid="ignore"):
        try:
            sol = optimize.least_squares(fun, theta0, jac=jac, method="lm", x_scale=1.0,
                                         max_nfev=max_nfev)
            if np.all(np.isfinite(sol.fun)) and \
                    np.max(np.abs(sol.x - theta0)) < _SEARCH_LOG_RANGE:
                return sol
        except ValueError:  # NaN or inf met inside the solver
            pass
        lo, hi = theta0 - _SEARCH_LOG_RANGE, theta0 + _SEARCH_LOG_RANGE
        sol = optimize.least_squares(fun, theta0, jac=jac, method="trf", bounds=(lo, hi),
                                     x_scale=1.0, max_nfev=max_nfev)
    sol.status = -99
    return sol


def _match(modes: list[Mode], ref_shapes: list[np.ndarray]) -> list[Mode | None]:
    """Modes reordered to match reference shapes (largest MAC first), so a mode keeps its
    identity when two frequencies cross. None where no oscillating mode is left for a
    reference (a trial damping can make a mode overdamped)."""
    out: list[Mode | None] = [None] * len(ref_shapes)
    if not modes:
        return out
    mac = np.array([[abs(r @ m.shape) ** 2 / ((r @ r) * (m.shape @ m.shape)) for m in modes]
                    for r in ref_shapes])
    mac = np.nan_to_num(mac, nan=0.0)
    for _ in range(min(len(ref_shapes), len(modes))):
        i, j = np.unravel_index(np.argmax(mac), mac.shape)
        out[i] = modes[j]
        mac[i, :] = -1
        mac[:, j] = -1
    return out


def _verify_gravity(params, c, d, model: ResponseModel) -> list[str]:
    """Linearize once more at the result; warn if the gravity terms moved noticeably."""
    other = ResponseModel(params.replace(**{C_KEY: c.tolist(), D_KEY: d.tolist()}),
                          sledge_free=model.sledge_free)
    change = float(np.max(np.abs(other.K_g - model.K_g)) / np.min(c))
    if change > 1e-4:
        return [f"the gravity stiffness moved by {change:.2g} of c at the result: "
                "re-run the fit from the fitted parameters"]
    return []
