"""Orthogonal correlation over whole periods: the responses of a stepped-sine recording.

For one step at frequency f the measured input u and every output y are projected on
cos and sin of 2 pi f t over an integer number of periods (orthogonal correlation,
Isermann and Münchhof 2011, ch. 5); the response is the ratio of the output's and the
*measured* input's fundamental phasors, G = Y / U, so that an actuator that does not
deliver the commanded force does not end up in the plant. The projection is done as a
least-squares fit on [1, t, cos k w t, sin k w t (k = 1, 2, 3)]: over whole periods of
whole samples it is the classic correlation; over periods that are not whole samples it
stays exact, because the fit uses the exact Gram matrix of the sampled regressors.
The fit also gives the harmonics at 2f and 3f (the correlation alone hides them) and the
residual noise. The standard error comes from the spread of the per-period estimates.

Besides the cabin IMU, every window gives the idle actuator's force and (when recorded)
the sledge IMU's six readings as phasors relative to the active force: the inputs the
plant really had besides the active force (the idle drive answers its neighbour's
stroke; the sledge gives on its guide rollers). The fit (:mod:`twin.ident.fit`) models
them as inputs; the per-period covariance of all of them is kept, so that their noise
counts in the standard errors of the corrected response. Steps are found in
:mod:`twin.ident.steps`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy import stats

from twin.errors import InputError
from twin.ident.steps import Window, assign_experiments, find_windows, refuse_second_excitation

CHANNELS = ("ax", "ay", "az")
SLEDGE_CHANNELS = ("sledge_ax", "sledge_ay", "sledge_az", "sledge_gx", "sledge_gy",
                   "sledge_gz")
__all__ = ["CHANNELS", "SLEDGE_CHANNELS", "Response", "Window", "correlate", "estimate",
           "find_windows"]


@dataclass
class Response:
    """Frequency response of one experiment: one actuator's force to the output channels.

    Arrays are indexed (step, channel); ``G`` in (m/s^2)/N, complex. An experiment is
    one actuator at one amplitude over one pass of its frequencies
    (:func:`twin.ident.steps.assign_experiments`); its index counts in time order.
    ``idle`` (N/N) is the idle actuator's force over the active one; ``sledge_imu``
    ((m/s^2)/N, (rad/s)/N) the sledge IMU's readings over the active force, None when
    the recording has no sledge IMU; ``cov`` the covariance of the means of
    [G (3), idle, sledge_imu (6)] from the per-period spread, (step, q, q), Hermitian.
    ``coherence`` (step, channel) is the magnitude-squared coherence of each output with
    the measured force at the step frequency over the step's periods (:func:`coherence`,
    dimensionless 0..1, NaN for a one-period step); ``phase_rad`` the phase of ``G``
    unwrapped along frequency per channel.
    """

    actuator: int
    f_hz: np.ndarray
    G: np.ndarray
    stderr: np.ndarray     # standard error of G (complex modulus) from the period spread
    snr_db: np.ndarray     # fundamental power over residual noise power, per channel
    h2: np.ndarray         # |Y(2f)| / |Y(f)|
    h3: np.ndarray         # |Y(3f)| / |Y(f)|
    input_thd: np.ndarray  # of the measured force
    n_periods: np.ndarray
    windows: list[Window] = field(default_factory=list)
    channels: tuple[str, ...] = CHANNELS
    experiment: int = 0
    amplitude_N: float = float("nan")
    idle: np.ndarray | None = None
    sledge_imu: np.ndarray | None = None
    cov: np.ndarray | None = None
    warnings: list[str] = field(default_factory=list)
    coherence: np.ndarray | None = None
    fs_hz: float = float("nan")  # sampling rate of the recording the response came from

    @property
    def idle_actuator(self) -> int:
        return 3 - self.actuator

    @property
    def phase_rad(self) -> np.ndarray:
        """Phase of ``G`` (rad), unwrapped along frequency (the steps are in frequency
        order) per channel, so a resonance's 180 degrees show as one sweep."""
        return np.unwrap(np.angle(self.G), axis=0)

    @property
    def thd(self) -> np.ndarray:
        return np.hypot(self.h2, self.h3)

    def to_dict(self) -> dict:
        """The ``twin ident frf --json`` object of this actuator."""
        out = {"actuator": self.actuator, "f_hz": self.f_hz.tolist()}
        for k, c in enumerate(self.channels):
            out[c] = np.column_stack([self.G[:, k].real, self.G[:, k].imag]).tolist()
        out["stderr"] = {c: self.stderr[:, k].tolist() for k, c in enumerate(self.channels)}
        out["thd"] = {c: self.thd[:, k].tolist() for k, c in enumerate(self.channels)}
        out["thd"]["force"] = self.input_thd.tolist()
        out["snr_db"] = {c: self.snr_db[:, k].tolist() for k, c in enumerate(self.channels)}
        out["n_periods"] = self.n_periods.tolist()
        out["phase_rad"] = {c: self.phase_rad[:, k].tolist()
                            for k, c in enumerate(self.channels)}
        if self.coherence is not None:
            out["coherence"] = {c: [float(v) if np.isfinite(v) else None  # strict JSON
                                    for v in self.coherence[:, k]]
                                for k, c in enumerate(self.channels)}
        out["experiment"] = self.experiment
        out["amplitude_N"] = self.amplitude_N
        if self.idle is not None:
            out["idle_force"] = np.column_stack([self.idle.real, self.idle.imag]).tolist()
        if self.sledge_imu is not None:
            for k, c in enumerate(SLEDGE_CHANNELS):
                out[c] = np.column_stack([self.sledge_imu[:, k].real,
                                          self.sledge_imu[:, k].imag]).tolist()
        return out


# ---- the estimate of one window ----------------------------------------------------------
def _regressors(n: int, f_hz: float, fs_hz: float) -> np.ndarray:
    t = np.arange(n) / fs_hz
    wt = 2 * np.pi * f_hz * t
    c1, s1 = np.cos(wt), np.sin(wt)
    c2, s2 = 2 * c1 * c1 - 1, 2 * s1 * c1       # the harmonics by the multiple-angle rules
    c3, s3 = c1 * (2 * c2 - 1), s1 * (2 * c2 + 1)
    return np.column_stack([np.ones(n), t - t.mean(), c1, s1, c2, s2, c3, s3])


def correlate(u: np.ndarray, Y: np.ndarray, fs_hz: float, f_hz: float, n_periods: int):
    """Orthogonal correlation of one window that holds ``n_periods`` periods of ``f_hz``.

    Parameters
    ----------
    u : ndarray (n,)
        Measured input over the window.
    Y : ndarray (n, m)
        Outputs over the same samples.

    Returns
    -------
    dict with ``G`` (m,), ``stderr`` (m,), ``snr_db`` (m,), ``h2``, ``h3`` (m,),
    ``input_thd`` (float), ``U`` (the input's phasor), ``resid_rms`` (m + 1: input and
    outputs, what the fit leaves), ``cov`` (m, m): covariance of the mean of the per-period
    estimates (Hermitian; ``stderr`` is the root of its diagonal); phasors are relative
    to the window's first sample.
    """
    n = len(u)
    D = np.column_stack([u, Y])
    X = _regressors(n, f_hz, fs_hz)
    # normal equations: 9 x 9, well conditioned over whole periods, and far cheaper than
    # an SVD-based lstsq of the (n, 9) regressor matrix
    coef = np.linalg.solve(X.T @ X, X.T @ D)
    phasor = coef[2::2] - 1j * coef[3::2]        # (harmonic, channel): y ~ Re(P e^{jkwt})
    resid = D - X @ coef
    noise_var = (resid ** 2).sum(axis=0) / max(n - X.shape[1], 1)
    U1 = phasor[0, 0]
    if abs(U1) == 0:
        raise InputError("correlation: the input has no component at the step frequency")
    Y1 = phasor[0, 1:]
    with np.errstate(divide="ignore", invalid="ignore"):
        h2 = np.abs(phasor[1, 1:]) / np.abs(Y1)
        h3 = np.abs(phasor[2, 1:]) / np.abs(Y1)
        snr = 10 * np.log10(np.abs(Y1) ** 2 / 2 / noise_var[1:])
    input_thd = float(np.hypot(abs(phasor[1, 0]), abs(phasor[2, 0])) / abs(U1))
    ph = _period_phasors(D, fs_hz, f_hz, n_periods, X[:, 2], X[:, 3])
    cov = _period_spread(ph)
    return {"G": Y1 / U1, "stderr": np.sqrt(np.diag(cov).real), "cov": cov,
            "coherence": coherence(ph), "snr_db": snr, "h2": h2, "h3": h3,
            "input_thd": input_thd,
            "U": U1, "resid_rms": np.sqrt(noise_var * max(n - X.shape[1], 1) / n)}


def coherence(ph: np.ndarray) -> np.ndarray:
    """Magnitude-squared coherence of each output with the input at the step frequency.

    The segments are the window's whole periods (rectangular window, no overlap), so
    the step frequency is exactly one bin of every segment; with ``U_k``, ``Y_k`` the
    fundamental phasors of period k (:func:`_period_phasors`) and N periods::

        gamma^2 = |sum_k conj(U_k) Y_k|^2 / (sum_k |U_k|^2 * sum_k |Y_k|^2)

    the cross- and auto-spectra averaged over the periods (Bendat and Piersol, Random
    Data). Dimensionless, 0..1: 1 when every period gives the same ratio Y/U, lower
    when noise, a nonlinearity or a drift makes the periods disagree (the share of the
    output's power at f that the input explains linearly). With the same input in
    every period and white output noise the estimate's expectation is
    gamma^2 + (1 - gamma^2) / N: few periods read high. One period alone is always
    coherent: NaN then (nothing measured).

    Parameters
    ----------
    ph : ndarray (N, 1 + m)
        Per-period phasors, the input first.

    Returns
    -------
    ndarray (m,)
    """
    if ph.shape[0] < 2:
        return np.full(ph.shape[1] - 1, np.nan)
    U, Y = ph[:, :1], ph[:, 1:]
    cross = np.abs((U.conj() * Y).sum(axis=0)) ** 2
    power = (np.abs(U) ** 2).sum() * (np.abs(Y) ** 2).sum(axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(power > 0, cross / power, np.nan)


def _period_spread(ph: np.ndarray) -> np.ndarray:
    """Covariance of the mean of the per-period estimates G_k (all channels).

    G_k = Y_k / U_k from the per-period phasors ``ph`` (N, 1 + m);
    cov = sum (dG_k dG_k^H) / (N - 1) / N, so its diagonal is se^2 with
    se = std(G_k) / sqrt(N) (complex modulus, N - 1 degrees of freedom).
    """
    n_periods = ph.shape[0]
    Gk = ph[:, 1:] / ph[:, :1]
    if n_periods < 2:
        return np.diag(np.full(Gk.shape[1], np.inf)).astype(complex)
    dev = Gk - Gk.mean(axis=0)
    return (dev.T @ dev.conj()) / ((n_periods - 1) * n_periods)


def _period_phasors(D: np.ndarray, fs_hz: float, f_hz: float, n_periods: int,
                    c: np.ndarray | None = None, s: np.ndarray | None = None) -> np.ndarray:
    """Fundamental phasor of every column of ``D`` in every whole period, (N, columns).

    Each period gets its own fit on [1, cos, sin] (its own mean taken out).
    """
    n = len(D)
    edges = np.round(np.arange(n_periods + 1) * fs_hz / f_hz).astype(int)
    edges[-1] = n
    if c is None or s is None:
        wt = 2 * np.pi * f_hz * np.arange(n) / fs_hz
        c, s = np.cos(wt), np.sin(wt)
    basis = (np.ones(n), c, s)
    # per-period normal equations from sums over each period (reduceat: one pass)
    G3 = np.empty((n_periods, 3, 3))
    for i in range(3):
        for j in range(i, 3):
            G3[:, i, j] = G3[:, j, i] = np.add.reduceat(basis[i] * basis[j], edges[:-1])
    rhs = np.stack([np.add.reduceat(b[:, None] * D, edges[:-1], axis=0) for b in basis], axis=1)
    coef = np.linalg.solve(G3, rhs)              # (period, 3, channel)
    return coef[:, 1] - 1j * coef[:, 2]


# ---- whole recordings --------------------------------------------------------------------
def estimate(f1, f2, Y: np.ndarray, fs_hz: float, cfg: dict, where: str = "recording",
             windows: list[Window] | None = None, sledge: np.ndarray | None = None,
             notes: list[str] | None = None,
             settle_target_s: float | None = None) -> list[Response]:
    """Frequency responses of every experiment found in a recording.

    Parameters
    ----------
    f1, f2 : ndarray (n,)
        Measured actuator forces, N.
    Y : ndarray (n, m)
        Output channels (cabin IMU ax, ay, az), m/s^2.
    fs_hz : float
        Sampling rate, Hz.
    cfg : dict
        The [detect] section of ``config/ident.toml``.
    where : str
        Names the recording in errors and notes.
    windows : list of Window, optional
        The measurement windows, when the caller knows them; else
        :func:`twin.ident.steps.find_windows` finds them in the forces. Either way the
        idle actuator must not excite (:func:`twin.ident.steps.check_idle`); windows
        without an experiment index get one.
    sledge : ndarray (n, 6), optional
        The sledge IMU: specific force ax, ay, az (m/s^2) and angular rate gx, gy, gz
        (rad/s), sensor axes. Without it the fit holds the sledge at rest (noted).
    notes : list of str, optional
        Receives the notes (steps left out or shortened, the sledge assumed at rest);
        each Response also carries those of its actuator and the general ones in
        ``warnings``.
    settle_target_s : float, optional
        With ``settle_s = "auto"``: the settle time wanted, s (see
        :func:`twin.ident.steps.find_windows`).

    Returns
    -------
    list of Response, one per experiment, in time order.
    """
    Y = np.asarray(Y, float)
    if not np.isfinite(Y).all():
        r, c = np.argwhere(~np.isfinite(Y))[0]
        raise InputError(f"{where}: output channel {CHANNELS[c] if c < 3 else c} is not "
                         f"finite at sample {r}")
    forces = (np.asarray(f1, float), np.asarray(f2, float))
    if sledge is not None:
        sledge = np.asarray(sledge, float)
        if sledge.shape != (len(Y), 6):
            raise InputError(f"{where}: the sledge IMU must have {len(Y)} rows and 6 "
                             f"columns {', '.join(SLEDGE_CHANNELS)}, got {sledge.shape}")
        if not np.isfinite(sledge).all():
            r, c = np.argwhere(~np.isfinite(sledge))[0]
            raise InputError(f"{where}: column {SLEDGE_CHANNELS[c]!r} is not finite at "
                             f"sample {r}")
    found: list[str] = []
    if windows is None:
        windows = find_windows(f1, f2, fs_hz, cfg, where, found, settle_target_s,
                               idle_check=False)
    else:  # windows the caller knows (a live run's plan)
        assign_experiments(windows, fs_hz, cfg)
    general = []
    if sledge is None:
        general.append(f"{where}: no sledge IMU ({', '.join(SLEDGE_CHANNELS)}): the sledge "
                       "is assumed at rest; if it moves under the actuator forces, the "
                       "fitted c and d are biased")
    if notes is not None:
        notes.extend(found + general)
    out = []
    for e in sorted({w.experiment for w in windows}):
        ws = sorted((w for w in windows if w.experiment == e), key=lambda w: w.f_hz)
        a = ws[0].actuator
        parts = []
        for w in ws:
            sl = slice(w.start, w.stop)
            cols = [Y[sl], forces[2 - a][sl, None]]
            if sledge is not None:
                cols.append(sledge[sl])
            p = correlate(forces[a - 1][sl], np.hstack(cols), fs_hz, w.f_hz, w.n_periods)
            # the idle actuator may answer (it is an input), but not excite on its own:
            # the rule of twin.ident.steps.check_idle, from this correlation
            m = Y.shape[1]
            r_on = float(np.hypot(abs(p["U"]) / np.sqrt(2), p["resid_rms"][0]))
            refuse_second_excitation(w, r_on, abs(p["G"][m] * p["U"]), abs(p["G"][m]),
                                     float(p["resid_rms"][m + 1]), cfg, where)
            parts.append(p)
        m = Y.shape[1]

        def stack(key, parts=parts, cut=slice(0, m)):
            return np.array([p[key][cut] if np.ndim(p[key]) else p[key] for p in parts])
        allG = np.array([p["G"] for p in parts])
        covs = np.array([p["cov"] for p in parts])
        idle = allG[:, m] if _significant(allG[:, m], covs[:, m, m].real,
                                          cfg["idle_input_significance"]) else None
        mine = [n for n in found if n.startswith(f"actuator {a}:")]
        out.append(Response(
            a, np.array([w.f_hz for w in ws]), allG[:, :m], stack("stderr"),
            stack("snr_db"), stack("h2"), stack("h3"), stack("input_thd"),
            np.array([w.n_periods for w in ws]), ws, experiment=int(e),
            amplitude_N=float(np.median([w.amplitude_N for w in ws])),
            idle=idle, sledge_imu=None if sledge is None else allG[:, m + 1:],
            cov=covs, warnings=mine + general, coherence=stack("coherence"),
            fs_hz=float(fs_hz)))
    return out


def _significant(x: np.ndarray, var: np.ndarray, alpha: float) -> bool:
    """Whether complex phasors ``x`` with variances ``var`` are more than noise: the sum
    of |x|^2 / var is Gamma(k, 1) for k noise-only phasors; significant above its
    1 - alpha quantile. An input that is only noise adds its noise to the model and
    nothing it could explain."""
    with np.errstate(divide="ignore", invalid="ignore"):
        z2 = np.where(var > 0, np.abs(x) ** 2 / var, np.inf)
    return bool(np.sum(z2) > stats.gamma.ppf(1.0 - alpha, len(x)))
