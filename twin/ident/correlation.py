"""Orthogonal correlation over whole periods, and the steps of a stepped sine found from data.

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
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twin.errors import InputError

CHANNELS = ("ax", "ay", "az")


@dataclass
class Window:
    """A measurement window: one actuator, a steady sine of ``f_hz`` over whole periods."""

    actuator: int
    f_hz: float
    start: int        # first sample
    n_periods: int
    stop: int         # one past the last sample
    amplitude_N: float


@dataclass
class Response:
    """Frequency response of one actuator's force to the output channels.

    Arrays are indexed (step, channel); ``G`` in (m/s^2)/N, complex.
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
    ``input_thd`` (float); phasors are relative to the window's first sample.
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
    return {"G": Y1 / U1, "stderr": _period_spread(D, fs_hz, f_hz, n_periods, X[:, 2], X[:, 3]),
            "snr_db": snr, "h2": h2, "h3": h3, "input_thd": input_thd}


def _period_spread(D: np.ndarray, fs_hz: float, f_hz: float, n_periods: int,
                   c: np.ndarray | None = None, s: np.ndarray | None = None) -> np.ndarray:
    """Standard error of G from the spread of the per-period estimates G_k.

    Each period gets its own fit on [1, cos, sin]; se = std(G_k) / sqrt(N) (complex
    modulus, N - 1 degrees of freedom).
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
    ph = coef[:, 1] - 1j * coef[:, 2]
    Gk = ph[:, 1:] / ph[:, :1]
    if n_periods < 2:
        return np.full(Gk.shape[1], np.inf)
    dev = np.abs(Gk - Gk.mean(axis=0)) ** 2
    return np.sqrt(dev.sum(axis=0) / (n_periods - 1) / n_periods)


# ---- finding the steps ---------------------------------------------------------------
def _crossings(x: np.ndarray, level: float) -> np.ndarray:
    """Upward zero crossings (fractional sample index) confirmed by a hysteresis of +-level.

    A crossing counts when the signal goes from below -level to above +level; its time is
    the linear interpolation of the last sign change before it, so noise near zero does
    not add crossings.
    """
    high = x > level
    idx = np.flatnonzero(high | (x < -level))
    if idx.size < 2:
        return np.empty(0)
    s = high[idx]
    ups = idx[1:][s[1:] & ~s[:-1]]
    # the last sample <= 0 before each confirmed crossing is the last upward zero
    # crossing (x[j] <= 0 < x[j + 1]) before it
    zc = np.flatnonzero((x[:-1] <= 0) & (x[1:] > 0))
    j = zc[np.searchsorted(zc, ups) - 1]
    return j + (-x[j]) / (x[j + 1] - x[j])


def _steady_runs(x: np.ndarray, cfg: dict) -> list[tuple[np.ndarray, float]]:
    """Runs of periods of a steady sine: (crossing times, amplitude in N) per run."""
    amax = max(x.max(), -x.min())       # max |x| without a temporary
    tc = _crossings(x, cfg["hysteresis"] * amax)
    if tc.size < 2:
        return []
    period = np.diff(tc)
    edges = np.floor(tc).astype(int) + 1
    # half peak-to-peak per period: sampling lowers it by at most 1 - cos(pi f / fs)
    amp = 0.5 * (np.maximum.reduceat(x, edges)[:-1] - np.minimum.reduceat(x, edges)[:-1])
    brk = np.abs(np.diff(period)) > cfg["period_rtol"] * period[1:]
    group = np.concatenate([[0], np.cumsum(brk)])
    runs = []
    for g in np.unique(group):
        sel = np.flatnonzero(group == g)
        peak = amp[sel].max()
        if peak < cfg["min_force_N"]:
            continue
        # the hold's level: the median of the periods near full amplitude, not the
        # largest one (a drive's overshoot after the ramp in would leave only its own
        # two or three periods within the band, and the step would be lost)
        level = float(np.median(amp[sel][amp[sel] >= 0.5 * peak]))
        ok = np.abs(amp[sel] - level) <= cfg["amplitude_rtol"] * level
        # longest contiguous run of full-amplitude periods: the hold, without the ramps
        best, start = (0, 0), None
        for k, flag in enumerate(np.append(ok, False)):
            if flag and start is None:
                start = k
            elif not flag and start is not None:
                best = max(best, (k - start, start))
                start = None
        length, first = best
        if length:
            p = sel[first:first + length]
            runs.append((tc[p[0]:p[-1] + 2], level))
    return runs


def find_windows(f1: np.ndarray, f2: np.ndarray, fs_hz: float, cfg: dict,
                 where: str = "recording") -> list[Window]:
    """Measurement windows of a stepped-sine recording, from the forces alone.

    A step is a run of periods whose length agrees to ``period_rtol`` and whose half
    peak-to-peak is within ``amplitude_rtol`` of the run's level (the median of its
    periods above half the largest); ``settle_s`` is
    skipped at its start and ``guard_periods`` before its end; the window is the whole
    periods in between, ending at a zero crossing. Raises :class:`InputError` for no
    excitation, both
    actuators active at once, and steps too short for the required periods.
    """
    forces = (np.asarray(f1, float), np.asarray(f2, float))
    for name, f in zip(("f1", "f2"), forces, strict=True):
        if not np.isfinite(f).all():
            k = int(np.flatnonzero(~np.isfinite(f))[0])
            raise InputError(f"{where}: column {name!r} is not finite at sample {k}")
    active = [max(f.max(), -f.min()) >= cfg["min_force_N"] if f.size else False
              for f in forces]
    if not any(active):
        raise InputError(f"{where}: no excitation found: |f1| and |f2| stay below "
                         f"{cfg['min_force_N']} N")
    windows: list[Window] = []
    short = []
    for a in (0, 1):
        if not active[a]:
            continue
        for tc, amp in _steady_runs(forces[a], cfg):
            # the period: least-squares slope of all crossing times of the run (noise on
            # the force jitters each crossing; two end crossings alone leave the
            # frequency several times noisier, which near a lightly damped mode is
            # an error in G of the order of its standard error)
            k = np.arange(len(tc)) - (len(tc) - 1) / 2
            f_hz = fs_hz * float(k @ k) / float(k @ (tc - tc.mean()))
            t_start = tc[0] + cfg["settle_s"] * fs_hz
            t_end = tc[-1] - cfg["guard_periods"] * fs_hz / f_hz
            n_per = int(np.floor((t_end - t_start) * f_hz / fs_hz + 1e-9))
            if n_per < cfg["min_periods"]:
                short.append((a + 1, f_hz, (tc[-1] - tc[0]) / fs_hz, n_per))
                continue
            stop = int(round(t_end))
            start = int(round(t_end - n_per * fs_hz / f_hz))
            windows.append(Window(a + 1, f_hz, start, n_per, stop, amp))
    if not windows:
        if short:
            a, f, dur, n = short[0]
            raise InputError(
                f"{where}: steps too short: actuator {a} at {f:.3g} Hz is steady for "
                f"{dur:.3g} s, which after the settle time {cfg['settle_s']} s leaves {max(n, 0)} "
                f"whole period(s); need {cfg['min_periods']} ({len(short)} such step(s))")
        raise InputError(f"{where}: steps too short for a whole period: the forces exceed "
                         f"{cfg['min_force_N']} N but hold no whole period of a steady sine "
                         "(equal periods at constant amplitude)")
    windows.sort(key=lambda w: w.start)
    _check_one_at_a_time(windows, forces, cfg, where)
    return windows


def _check_one_at_a_time(windows, forces, cfg, where) -> None:
    for w in windows:
        on = forces[w.actuator - 1][w.start:w.stop]
        off = forces[2 - w.actuator][w.start:w.stop]
        r_on, r_off = np.sqrt(np.mean(on ** 2)), np.sqrt(np.mean(off ** 2))
        if r_off > cfg["other_actuator_max_ratio"] * r_on:
            raise InputError(
                f"{where}: both actuators active at once: during the {w.f_hz:.3g} Hz step of "
                f"f{w.actuator} (samples {w.start}..{w.stop}) f{3 - w.actuator} has "
                f"{r_off:.3g} N RMS against {r_on:.3g} N; excite one actuator at a time")


# ---- whole recordings --------------------------------------------------------------------
def estimate(f1, f2, Y: np.ndarray, fs_hz: float, cfg: dict, where: str = "recording",
             windows: list[Window] | None = None) -> list[Response]:
    """Frequency responses of every actuator found in a recording.

    Parameters
    ----------
    f1, f2 : ndarray (n,)
        Measured actuator forces, N.
    Y : ndarray (n, m)
        Output channels (cabin IMU ax, ay, az), m/s^2.
    cfg : dict
        The [detect] section of ``config/ident.toml``.
    windows : list of Window, optional
        The measurement windows, when the caller knows them; else
        :func:`find_windows` finds them in the forces. Either way only one actuator may
        excite at a time.

    Returns
    -------
    list of Response, one per actuator found, actuator 1 first.
    """
    Y = np.asarray(Y, float)
    if not np.isfinite(Y).all():
        r, c = np.argwhere(~np.isfinite(Y))[0]
        raise InputError(f"{where}: output channel {CHANNELS[c] if c < 3 else c} is not "
                         f"finite at sample {r}")
    forces = (np.asarray(f1, float), np.asarray(f2, float))
    if windows is None:
        windows = find_windows(f1, f2, fs_hz, cfg, where)
    else:  # windows the caller knows (a live run's plan): the idle actuator still idles
        _check_one_at_a_time(windows, forces, cfg, where)
    out = []
    for a in (1, 2):
        ws = sorted((w for w in windows if w.actuator == a), key=lambda w: w.f_hz)
        if not ws:
            continue
        parts = [correlate(forces[a - 1][w.start:w.stop], Y[w.start:w.stop], fs_hz, w.f_hz,
                           w.n_periods) for w in ws]

        def stack(key, parts=parts):
            return np.array([p[key] for p in parts])
        out.append(Response(a, np.array([w.f_hz for w in ws]), stack("G"), stack("stderr"),
                            stack("snr_db"), stack("h2"), stack("h3"), stack("input_thd"),
                            np.array([w.n_periods for w in ws]), ws))
    return out
