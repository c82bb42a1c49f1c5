"""The steps of a stepped-sine recording found from the forces alone, and its experiments.

A step is a run of periods of the active actuator's force whose length agrees to
``period_rtol`` and whose half peak-to-peak holds within ``amplitude_rtol`` of the run's
level. Its measurement window skips a settle time at the start and ``guard_periods``
before the end; its frequency is the least-squares sine fit of the window
(:func:`window_frequency`), not the crossings of the whole run. The settle time is a
number of seconds from ``[detect] settle_s`` or, with ``settle_s = "auto"``,
``settle_time_constants`` decay time constants of the slowest mode of eq. (5) for the
starting parameter set, or all of a long step but the window the plan keeps
(``window_s``, ``window_periods``), cut down where a step is too short to leave the
minimum window after it. Steps are grouped into experiments (one
actuator, one amplitude, one pass over the frequencies), never merged across them.
Every step left out or shortened is named in the notes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.errors import InputError


@dataclass
class Window:
    """A measurement window: one actuator, a steady sine of ``f_hz`` over whole periods.

    ``experiment`` is the index of the experiment (in time order) it belongs to, None
    until :func:`assign_experiments` sets it.
    """

    actuator: int
    f_hz: float
    start: int        # first sample
    n_periods: int
    stop: int         # one past the last sample
    amplitude_N: float
    experiment: int | None = None
    run_start: int | None = None   # the steady run it was cut from (samples)
    run_stop: int | None = None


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


def _steady_runs(x: np.ndarray, cfg: dict, fs_hz: float):
    """Runs of periods of a steady sine: (crossing times, amplitude in N) per run, and
    the steps that never held a steady amplitude as (f_hz, t_s) pairs."""
    amax = max(x.max(), -x.min())       # max |x| without a temporary
    tc = _crossings(x, cfg["hysteresis"] * amax)
    if tc.size < 2:
        return [], []
    period = np.diff(tc)
    edges = np.floor(tc).astype(int) + 1
    # half peak-to-peak per period: sampling lowers it by at most 1 - cos(pi f / fs)
    amp = 0.5 * (np.maximum.reduceat(x, edges)[:-1] - np.minimum.reduceat(x, edges)[:-1])
    brk = np.abs(np.diff(period)) > cfg["period_rtol"] * period[1:]
    group = np.concatenate([[0], np.cumsum(brk)])
    runs, unsteady = [], []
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
        elif sel.size >= cfg["min_periods"]:  # a step's worth of periods, never steady
            unsteady.append((fs_hz / float(np.median(period[sel])), tc[sel[0]] / fs_hz))
    return runs, unsteady


def _note_groups(items: dict, notes: list[str]) -> None:
    """One note per (actuator, reason): the frequencies it concerns, in order."""
    for (a, reason), fs in items.items():
        listed = ", ".join(f"{f:.4g}" for f in sorted({round(f, 4) for f in fs}))
        notes.append(f"actuator {a}: step(s) at {listed} Hz {reason}")


def _auto_settle_s(steady_s: float, f_hz: float, target_s: float, cfg: dict):
    """The settle time of one step with ``settle_s = "auto"`` and whether it was cut
    short of ``target_s``: all but the kept window (``window_s``, ``window_periods``) of a
    long step, at least the target, at most what leaves the minimum window."""
    most = steady_s - max(cfg["min_periods"] / f_hz, cfg["min_window_s"])
    kept = steady_s - max(cfg["window_periods"] / f_hz, cfg["window_s"])
    settle = min(max(target_s, kept), max(most, 0.0))
    return settle, 0 <= most < target_s


def find_windows(f1: np.ndarray, f2: np.ndarray, fs_hz: float, cfg: dict,
                 where: str = "recording", notes: list[str] | None = None,
                 settle_target_s: float | None = None, idle_check: bool = True
                 ) -> list[Window]:
    """Measurement windows of a stepped-sine recording, from the forces alone.

    Parameters
    ----------
    f1, f2 : ndarray (n,)
        Measured actuator forces, N.
    fs_hz : float
        Sampling rate, Hz.
    cfg : dict
        The [detect] section of ``config/ident.toml``.
    notes : list of str, optional
        Receives a note for every step left out or shortened (actuator, frequency,
        reason).
    settle_target_s : float, optional
        With ``settle_s = "auto"``: the settle time wanted per step, s (default
        :func:`twin.ident.settle.target_settle_s` of the default parameter set).
    idle_check : bool
        Check the idle actuator (:func:`check_idle`); False for a caller that checks it
        from its own correlation of the windows (:func:`twin.ident.correlation.estimate`).

    Returns
    -------
    list of Window, in time order, each with its experiment index.

    Raises :class:`InputError` for no excitation, a second excitation while one
    actuator steps (:func:`check_idle`) and steps too short for the required periods.
    """
    notes = [] if notes is None else notes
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
    auto = cfg["settle_s"] == "auto"
    if auto and settle_target_s is None:
        from twin.ident.settle import target_settle_s
        settle_target_s = target_settle_s()
    windows: list[Window] = []
    short, left, shortened = [], {}, {}
    for a in (0, 1):
        if not active[a]:
            continue
        runs, unsteady = _steady_runs(forces[a], cfg, fs_hz)
        for f_hz, _ in unsteady:
            left.setdefault((a + 1, f"left out: the force amplitude never held within "
                                    f"{cfg['amplitude_rtol']:.0%} (not steady)"),
                            []).append(f_hz)
        for tc, amp in runs:
            # a first period: least-squares slope of all crossing times of the run (noise on
            # the force jitters each crossing; two end crossings alone leave the
            # frequency several times noisier, which near a lightly damped mode is
            # an error in G of the order of its standard error)
            k = np.arange(len(tc)) - (len(tc) - 1) / 2
            f_hz = fs_hz * float(k @ k) / float(k @ (tc - tc.mean()))
            t_end = tc[-1] - cfg["guard_periods"] * fs_hz / f_hz
            if auto:
                settle, cut = _auto_settle_s((t_end - tc[0]) / fs_hz, f_hz, settle_target_s,
                                             cfg)
                if cut:
                    shortened.setdefault(a + 1, []).append((f_hz, settle))
            else:
                settle = cfg["settle_s"]
            t_start = tc[0] + settle * fs_hz
            n_per = int(np.floor((t_end - t_start) * f_hz / fs_hz + 1e-9))
            if n_per < cfg["min_periods"]:
                if len(tc) < 3:  # one period shows no steady sine: a ramp, not a step
                    continue
                dur = (tc[-1] - tc[0]) / fs_hz
                short.append((a + 1, f_hz, dur, n_per))
                left.setdefault((a + 1, f"left out: too short (steady for less than the "
                                        f"settle time, {cfg['min_periods']} periods and "
                                        f"{cfg['guard_periods']} guard periods)"),
                                []).append(f_hz)
                continue
            stop = int(round(t_end))
            start = int(round(t_end - n_per * fs_hz / f_hz))
            f_hz = window_frequency(forces[a][start:stop], f_hz, fs_hz)
            start = int(round(t_end - n_per * fs_hz / f_hz))
            windows.append(Window(a + 1, f_hz, start, n_per, stop, amp,
                                  run_start=int(tc[0]), run_stop=int(np.ceil(tc[-1]))))
    windows = _without_idle_answers(windows, forces, left)
    if not windows:
        if short:
            a, f, dur, n = short[0]
            settle = settle_target_s if auto else cfg["settle_s"]
            raise InputError(
                f"{where}: steps too short: actuator {a} at {f:.3g} Hz is steady for "
                f"{dur:.3g} s, which after the settle time {settle:.3g} s leaves {max(n, 0)} "
                f"whole period(s); need {cfg['min_periods']} ({len(short)} such step(s))")
        raise InputError(f"{where}: steps too short for a whole period: the forces exceed "
                         f"{cfg['min_force_N']} N but hold no whole period of a steady sine "
                         "(equal periods at constant amplitude)")
    _note_groups(left, notes)
    for a, items in shortened.items():
        lo, hi = min(s for _, s in items), max(s for _, s in items)
        notes.append(f"actuator {a}: settle time shortened to {lo:.2f}..{hi:.2f} s of the "
                     f"{settle_target_s:.2f} s wanted ([plan] settle_time_constants of the "
                     "slowest mode) at "
                     + ", ".join(f"{f:.4g}" for f in sorted({round(f, 4) for f, _ in items}))
                     + " Hz: the steps "
                     "are too short for more after the minimum window")
    windows.sort(key=lambda w: w.start)
    if idle_check:
        check_idle(windows, forces, fs_hz, cfg, where)
    assign_experiments(windows, fs_hz, cfg)
    return windows


def assign_experiments(windows: list[Window], fs_hz: float, cfg: dict) -> None:
    """Give every window (in time order) its experiment index, in place.

    A new experiment starts when the actuator changes, when the amplitude jumps from the
    previous step's by more than a factor 1 + ``experiment_amplitude_rtol``, after a
    pause longer than ``experiment_pause_s`` between two steps, when a frequency already
    in the experiment comes again, or when the sweep turns (down after up, up after
    down). Windows the caller numbered keep their numbers.
    """
    if all(w.experiment is not None for w in windows):
        return
    ws = sorted(windows, key=lambda w: w.start)
    exp, cur = -1, []
    for w in ws:
        new = not cur
        if cur:
            last = cur[-1]
            gap_s = ((w.run_start if w.run_start is not None else w.start)
                     - (last.run_stop if last.run_stop is not None else last.stop)) / fs_hz
            rtol = cfg["period_rtol"]
            repeat = any(abs(w.f_hz - c.f_hz) <= rtol * w.f_hz for c in cur)
            turned = len(cur) >= 2 and (np.sign(w.f_hz - last.f_hz)
                                        != np.sign(cur[1].f_hz - cur[0].f_hz))
            # against the previous step: a drive's delivered amplitude drifts along a
            # sweep (the emulator's PI drives: 400 N at 2 Hz, 470 N at 11 Hz)
            jump = abs(np.log(w.amplitude_N / last.amplitude_N))
            new = (w.actuator != last.actuator or gap_s > cfg["experiment_pause_s"]
                   or jump > np.log1p(cfg["experiment_amplitude_rtol"]) or repeat or turned)
        if new:
            exp, cur = exp + 1, []
        cur.append(w)
        w.experiment = exp


def window_frequency(x: np.ndarray, f0_hz: float, fs_hz: float) -> float:
    """The frequency (Hz) of the sine in ``x`` (one window, whole periods near ``f0_hz``):
    the least-squares fit of :func:`_fundamentals`' model (mean, trend, fundamental and
    two harmonics) with the least residual, searched within a quarter of the window's
    frequency resolution around ``f0_hz``.

    The crossings of the whole steady run time its start as well, where the free decay
    that the ramp started still beats with the drive's own answer to it; a few ppm of
    frequency there put a lightly damped mode's response off by ``1 / (2 zeta)`` times
    as much, far beyond its standard error. Inside the window the mechanism has settled.
    """
    from scipy import optimize

    half = 0.25 * fs_hz / len(x)
    res = optimize.minimize_scalar(
        lambda f: float(_fundamentals(x[:, None], f, fs_hz)[1][0]),
        bounds=(f0_hz - half, f0_hz + half), method="bounded",
        options={"xatol": 1e-10 * f0_hz})
    return float(res.x) if res.fun <= _fundamentals(x[:, None], f0_hz, fs_hz)[1][0] else f0_hz


def _fundamentals(D: np.ndarray, f_hz: float, fs_hz: float):
    """Fundamental phasors of the columns of ``D`` (n, m) at ``f_hz`` and the RMS of what
    is left after the mean, a trend and the first three harmonics are fitted out."""
    n = len(D)
    t = np.arange(n) / fs_hz
    wt = 2 * np.pi * f_hz * t
    c1, s1 = np.cos(wt), np.sin(wt)
    c2, s2 = 2 * c1 * c1 - 1, 2 * s1 * c1       # the harmonics by the multiple-angle rules
    X = np.column_stack([np.ones(n), t - t.mean(), c1, s1, c2, s2, c1 * (2 * c2 - 1),
                         s1 * (2 * c2 + 1)])
    # normal equations: 8 x 8 and well conditioned over whole periods
    coef = np.linalg.solve(X.T @ X, X.T @ D)
    rest = np.sqrt(np.mean((D - X @ coef) ** 2, axis=0))
    return coef[2] - 1j * coef[3], rest


def _without_idle_answers(windows: list[Window], forces, left: dict) -> list[Window]:
    """The windows less those of an idle drive answering its neighbour: a steady sine
    on one actuator while the other's force is larger (near a mode the idle drive's
    answer holds tens of newtons, steady enough to look like a step)."""
    kept = []
    for w in windows:
        own = forces[w.actuator - 1][w.start:w.stop]
        other = forces[2 - w.actuator][w.start:w.stop]
        if np.mean(other ** 2) > np.mean(own ** 2):
            left.setdefault((w.actuator, f"left out: the idle drive's answer to "
                                         f"f{3 - w.actuator}'s excitation"), []).append(w.f_hz)
        else:
            kept.append(w)
    return kept


def check_idle(windows, forces, fs_hz: float, cfg: dict, where: str) -> None:
    """Refuse a real second excitation; let the idle drive's own answer through.

    The idle actuator's current loop answers the stroke its neighbour drives (back-EMF):
    a force at the step's frequency, small against the active one. The identification
    models that force as a second input. A second excitation is what the loop does not
    do on its own: content off the step's frequency and harmonics above
    ``other_actuator_max_ratio`` of the active RMS, or a fundamental above
    ``idle_fundamental_max_ratio`` of the active one.
    """
    for w in windows:
        on = forces[w.actuator - 1][w.start:w.stop]
        off = forces[2 - w.actuator][w.start:w.stop]
        r_on = float(np.sqrt(np.mean((on - on.mean()) ** 2)))
        (p_on, p_off), (_, rest) = _fundamentals(np.column_stack([on, off]), w.f_hz, fs_hz)
        refuse_second_excitation(w, r_on, abs(p_off), abs(p_off) / max(abs(p_on), 1e-300),
                                 rest, cfg, where)


def refuse_second_excitation(w: Window, r_on: float, idle_N: float, ratio: float,
                             rest: float, cfg: dict, where: str) -> None:
    """The rule of :func:`check_idle` for one window: the active force's RMS ``r_on``,
    the idle one's fundamental ``idle_N`` (N) and its ratio to the active one's, and the
    idle force's RMS off the step's frequency and harmonics ``rest`` (N)."""
    if rest > cfg["other_actuator_max_ratio"] * r_on \
            or ratio > cfg["idle_fundamental_max_ratio"]:
        what = (f"{rest:.3g} N RMS off the step's frequency" if rest >
                cfg["other_actuator_max_ratio"] * r_on else
                f"a fundamental of {idle_N:.3g} N ({ratio:.0%} of the active one)")
        raise InputError(
            f"{where}: both actuators active at once: during the {w.f_hz:.3g} Hz step of "
            f"f{w.actuator} (samples {w.start}..{w.stop}, {r_on:.3g} N RMS) "
            f"f{3 - w.actuator} has {what}; excite one actuator at a time")
