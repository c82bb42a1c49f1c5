"""A live identification run as a protocol: samples in, commands and events out.

No threads, no bus and no clock of its own: whoever drives it (the server's bus adapter,
:mod:`twin.server.ident_runs`, or a test with an in-process plant) adds the car's sensor
batches to a :class:`~twin.ident.sample_store.SampleStore`, calls
:meth:`LiveRun.advance` with the newest common sample index and the wall time, and sends
the :class:`Commands` it returns to the tower. The run raises :class:`RunFailed` with a
message for the user when the tower does not play what it is sent.

The tower plays one setpoint per sample of its own clock and acknowledges nothing, so
the run is paced by the sensor clock: it keeps the commands ``lead_s`` of sensor time
ahead of the newest sample (more when the car's clock runs fast against the wall, and at
least ``lead_gap_factor`` x the longest wait for new samples seen so far), estimates
where the tower plays each step from the measured forces (:meth:`LiveRun._align`), plays
a step again whose measured hold is not the commanded steady sine
(:meth:`LiveRun._disturbance`), and fails when the measured force stops following the
commands (:meth:`LiveRun._check_follows`). The settings are those of
``config/server.toml`` [ident_runs] (:mod:`twin.server.ident_runs` explains each key).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from twin.ident.correlation import Window
from twin.ident.sample_store import SampleStore
from twin.ident.timeline import Entry, Timeline

ALIGN_CONTEXT_S = 1.5  # the setpoints matched either side of a step's start (_align)
FORCE_QUIET_WINDOW_S = 0.05  # the abort's quiet check looks at this much of the forces


class RunFailed(Exception):  # noqa: N818 (a run's end, as the user reads it)
    """The run ends ``failed`` with this message."""


@dataclass(frozen=True)
class Commands:
    """Setpoints for the tower: ``setpoints`` (n, 2) newtons for actuators 1 and 2 from
    sensor time ``t0_ns`` at ``dt_ns``."""

    t0_ns: int
    dt_ns: int
    setpoints: np.ndarray


@dataclass
class Tick:
    """What one :meth:`LiveRun.advance` produced: commands to send, notes for the run's
    ``info``, warnings, the progress, and whether the run has measured everything."""

    commands: list[Commands] = field(default_factory=list)
    notes: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    progress: dict | None = None
    done: bool = False


def check_standstill(speed_m_s: float | None, limit_m_s: float, car: str, verb: str) -> None:
    """:class:`RunFailed` when the car moves faster than the tower accepts commands at."""
    if speed_m_s is not None and abs(speed_m_s) > limit_m_s:
        raise RunFailed(
            f"car {car}: the car {verb} (speed {speed_m_s:.3g} m/s > {limit_m_s} m/s); the "
            "tower refuses actuator commands while it travels: start the run at standstill")


class LiveRun:
    """The streaming protocol of one live run over a :class:`Timeline`.

    Parameters
    ----------
    timeline : Timeline
        The setpoints to play (its entries learn where the tower played them).
    store : SampleStore
        The car's samples; the run reads it, never writes it.
    settings : dict
        ``config/server.toml`` [ident_runs], checked.
    car : str
        The car's name, for the messages.
    abort_key : str
        Where the car's abort is published, for the messages.
    actuators : tuple of int
        The actuators the run excites (their forces are checked).
    amplitude_N : float
        The steps' amplitude, N.
    now_s : float
        The wall time at the start, s (the deadline counts from it).
    """

    def __init__(self, timeline: Timeline, store: SampleStore, settings: dict, car: str,
                 abort_key: str, actuators: tuple[int, ...], amplitude_N: float,
                 now_s: float):
        s = self.settings = settings
        self.tl, self.store, self.car, self.actuators = timeline, store, car, actuators
        self.abort_key = abort_key
        fs = self.fs = timeline.fs
        self.amplitude_N = amplitude_N
        self.lead_min = int(round(s["lead_s"] * fs))
        self.tail = int(round(s["tail_s"] * fs))
        self.win = max(int(round(s["follow_window_s"] * fs)), 2)
        self.check_every = max(self.win // 2, 1)
        shortest = min(st.duration_s for _, st in timeline.steps)
        self.search = max(int(round(min(s["align_search_s"], 0.4 * shortest) * fs)), 1)
        self.align_ctx = int(round(ALIGN_CONTEXT_S * fs))
        self.deadline_s = now_s + s["deadline_factor"] * len(timeline.cmd) / fs \
            + s["deadline_margin_s"]
        self.k0: int | None = None
        self.t_first_ns = 0
        self.sent = 0
        self.underruns = 0
        self.replays = 0
        self.dry = False
        self.last_check = 0
        self.last_glitch = -10 * self.win
        self.refused_since: float | None = None
        self.next_align = 0
        self.newest = store.newest()
        self.last_new_s = now_s
        self.max_gap_s = 0.0
        self.lead: int | None = None
        self.disturbed: list[dict] = []

    def advance(self, newest: int, now_s: float) -> Tick:
        """The run with the samples up to ``newest`` (one past the newest common index) at
        wall time ``now_s``: what to send and what to tell. Raises :class:`RunFailed`."""
        s, tl, tick = self.settings, self.tl, Tick()
        self._watch_data(newest, now_s, tick)
        check_standstill(self.store.speed_m_s, s["standstill_speed_m_s"], self.car,
                         "started to travel" if self.sent else "travels")
        if self.k0 is None:
            # the tower plays our first setpoint in its next block but one (the block
            # after the newest may be computed already); aligned below
            self.k0 = self.newest + self.store.last_batch_n
            tl.entries[0].k0 = self.k0
            self.t_first_ns = self.store.ref_t0 + self.k0 * self.store.dt_ns
            tick.notes.update(underruns=0, replays=0, lead_s=s["lead_s"])
        played = self._played(tick)
        while self.next_align < len(tl.entries) and played >= \
                tl.entries[self.next_align].loud + self.align_ctx + self.search:
            self.k0 = self._align(self.next_align, self.k0, tick)
            played = self.newest - self.k0
            self.next_align += 1
        self._send(played, now_s, tick)
        entry = tl.entry_at(min(max(played, 0), len(tl.cmd) - 1))
        self._check_holds(tick)
        if (played >= self.win and played - self.last_check >= self.check_every
                and played - self.last_glitch > 2 * self.win):
            self.last_check = played
            self._check_refusal(played, now_s)
        if played >= len(tl.cmd) + self.tail and all(e.checked for e in tl.entries):
            entry, tick.done = tl.entries[-1], True
        a, st = tl.steps[entry.step]
        step = len(tl.steps) if tick.done else entry.step + 1
        tick.progress = {"step": step, "of": len(tl.steps), "f_hz": st.f_hz,
                         "actuator": a, "replays": self.replays}
        return tick

    # -- the parts of a tick -------------------------------------------------------------
    def _watch_data(self, newest: int, now_s: float, tick: Tick) -> None:
        s = self.settings
        if newest != self.newest:
            if now_s - self.last_new_s > self.max_gap_s:
                self.max_gap_s = now_s - self.last_new_s
                tick.notes["max_data_gap_wall_s"] = round(self.max_gap_s, 4)
            self.newest, self.last_new_s = newest, now_s
        elif now_s - self.last_new_s > s["stall_timeout_s"]:
            raise RunFailed(f"car {self.car}: the sensor data stopped (nothing new for "
                            f"{s['stall_timeout_s']} s)")
        if now_s > self.deadline_s:
            raise RunFailed(
                f"car {self.car}: the run passed its deadline ({s['deadline_factor']} x the "
                f"plan's {len(self.tl.cmd) / self.fs:.1f} s + {s['deadline_margin_s']} s)")

    def _played(self, tick: Tick) -> int:
        """Timeline positions played so far; a queue that ran dry (seen from here: the
        tower held the last setpoint) shifts where the rest plays."""
        played = self.newest - self.k0
        if self.sent < len(self.tl.cmd) and played > self.sent:
            hit = self.tl.entry_at(self.sent)
            if not hit.checked:  # (a checked one ran dry in its ramp out: harmless)
                hit.disturbed = hit.disturbed or "the command stream ran dry"
            self.k0 += played - self.sent
            played = self.last_glitch = self.sent
            if not self.dry:
                self.underruns += 1
                tick.notes["underruns"] = self.underruns
            self.dry = True
        else:
            self.dry = False
        return played

    def _send(self, played: int, now_s: float, tick: Tick) -> None:
        s, n_total = self.settings, len(self.tl.cmd)
        # the wall time ahead covers the longest wait for new samples seen so far: a
        # process (this one or the tower's) stalled that long drains the queue by as
        # much, in sensor time, before it can be topped up
        lead_wall = min(max(s["min_lead_wall_s"], s["lead_gap_factor"] * self.max_gap_s),
                        max(s["max_lead_wall_s"], s["min_lead_wall_s"]))
        lead = max(self.lead_min,
                   int(lead_wall * self.store.speed_estimate(now_s) * self.fs))
        if lead != self.lead:
            self.lead = tick.notes["lead_samples"] = lead
        batch, dt_ns = s["command_batch_samples"], self.store.dt_ns
        while self.sent < n_total and self.sent < played + lead:
            n = min(batch, n_total - self.sent)
            # the intended sensor time; strictly increasing whatever the estimate of k0
            # does (the tower drops a batch that goes back in time)
            tick.commands.append(Commands(self.t_first_ns + self.sent * dt_ns, dt_ns,
                                          self.tl.cmd[self.sent:self.sent + n]))
            self.sent += n

    def _check_holds(self, tick: Tick) -> None:
        """Every entry whose hold has been measured: disturbed (played again) or not."""
        s, tl = self.settings, self.tl
        for e in tl.entries:
            if e.checked or e.k0 is None or self.newest < e.k0 + e.hold[1]:
                continue
            e.checked = True
            why = e.disturbed or self._disturbance(e)
            if why is None:
                continue
            e.disturbed = why
            self.replays += 1
            a, st = tl.steps[e.step]
            if tl.times_disturbed(e.step) >= 2:
                raise RunFailed(
                    f"car {self.car}: the step at {st.f_hz:.4g} Hz of actuator {a} was "
                    f"disturbed twice ({why}): the tower does not play the commands as "
                    "sent (some refused: force or frequency limit? see the tower's log), "
                    "or the command stream keeps stalling")
            if self.replays > s["max_replays"]:
                raise RunFailed(
                    f"car {self.car}: {self.replays} steps disturbed, the last at "
                    f"{st.f_hz:.4g} Hz ({why}); at most {s['max_replays']} replays: is the "
                    "machine too busy or the bus too slow?")
            tl.replay(e.step)
            self.disturbed.append({"f_hz": st.f_hz, "actuator": a, "why": why})
            tick.notes.update(replays=self.replays, disturbed=list(self.disturbed))
            tick.warnings.append(f"step {st.f_hz:.4g} Hz of actuator {a} disturbed "
                                 f"({why}): played again")

    def _check_refusal(self, played: int, now_s: float) -> None:
        refusal = self._check_follows(played)
        if refusal is None:
            self.refused_since = None
        elif self.store.abort_seen:
            raise RunFailed(f"{refusal}: the car was aborted on {self.abort_key} during the "
                            "run (publish 'reset' there to clear it)")
        elif self.refused_since is None:
            self.refused_since = now_s
        elif now_s - self.refused_since >= self.settings["follow_persist_s"]:
            raise RunFailed(f"{refusal}: the tower refuses them (force or frequency limit, "
                            "the car travelling, or an abort)")

    # -- what the measured forces say ----------------------------------------------------
    def _align(self, i: int, k0: int, tick: Tick) -> int:
        """Where the tower played entry ``i``: the shift, within ``search`` samples of the
        estimate ``k0``, that best matches the measured forces to the setpoints from
        ``ALIGN_CONTEXT_S`` before the entry's start to as long after its ramp in (the
        largest normalized cross-correlation). The frequency change between the steps and
        the ramps make it unambiguous, unlike one sine's phase; and a dropout of the
        previous step (the tower's queue ran dry: watchdog ramp, then zero) cannot pose
        as the low between the steps. Sets the entry's ``k0``; returns the ``k0`` to go
        on with."""
        tl, search = self.tl, self.search
        e = tl.entries[i]
        p0, p1 = max(e.start - self.align_ctx, 0), min(e.loud + self.align_ctx, len(tl.cmd))
        # shifts d: timeline position p played at sensor index k0 + d + p (the first
        # entry's earliest shifts may reach before the first sample received)
        d_lo = max(-search, self.store.first_index() - (k0 + p0))
        e.k0 = k0
        if d_lo > search:
            return k0
        n = search - d_lo + 1
        dot, m2, c2 = np.zeros(n), np.zeros(n), 0.0
        for a in self.actuators:
            c = tl.cmd[p0:p1, a - 1]
            m = np.nan_to_num(self.store.window(f"f{a}", k0 + p0 + d_lo,
                                                k0 + p1 + search)[:, 0])
            dot += np.correlate(m, c, mode="valid")
            cum = np.concatenate([[0.0], np.cumsum(m * m)])
            m2 += cum[len(c):] - cum[:n]
            c2 += float(c @ c)
        # normalized: a plain correlation would rather lay the quiet ramp in over the
        # loud hold that follows it
        score = dot / np.sqrt(np.maximum(m2 * c2, 1e-300))
        best = int(np.argmax(score))
        if score[best] < 0.5:  # the measured forces do not look like the setpoints
            e.disturbed = e.disturbed or "no force measured at its start"
            return k0
        e.k0 = k0 + d_lo + best
        if i == 0:
            tick.notes["start_correction_samples"] = e.k0 - k0
        return e.k0

    def _disturbance(self, e: Entry) -> str | None:
        """Why the measured force of an entry's hold is not the commanded steady sine
        (a least-squares sine of its frequency leaves more than ``disturbance_rtol`` of
        the amplitude, or the amplitude is off by more than a fifth), or None."""
        a, st = self.tl.steps[e.step]
        f = self.store.window(f"f{a}", e.k0 + e.hold[0], e.k0 + e.hold[1])[:, 0]
        good = np.isfinite(f)
        if good.sum() < 0.9 * len(f):
            return f"{int((~good).sum())} of its {len(f)} force samples missing"
        t = np.flatnonzero(good) / self.fs
        X = np.column_stack([np.ones_like(t), np.cos(2 * np.pi * st.f_hz * t),
                             np.sin(2 * np.pi * st.f_hz * t)])
        coef, *_ = np.linalg.lstsq(X, f[good], rcond=None)
        resid = float(np.sqrt(np.mean((f[good] - X @ coef) ** 2)))
        amp = float(np.hypot(coef[1], coef[2]))
        limit = self.settings["disturbance_rtol"]
        if resid > limit * st.amplitude_N:
            return (f"the measured force leaves {resid:.3g} N RMS off a steady sine, more "
                    f"than {limit:.0%} of {st.amplitude_N:.4g} N")
        if abs(amp / st.amplitude_N - 1) > 0.2:
            return f"measured amplitude {amp:.4g} N against {st.amplitude_N:.4g} N"
        return None

    def _check_follows(self, played: int) -> str | None:
        """A refusal's description when the measured force of the last ``win`` samples
        stays below ``follow_ratio`` of the commanded, else None."""
        s, cmd, win, k0 = self.settings, self.tl.cmd, self.win, self.k0
        lo, hi = played - win, min(played, len(cmd))
        shift = win // 2
        if hi - lo < win // 2 or lo - shift < 0 or hi + shift > len(cmd):
            return None
        amp_rms = self.amplitude_N / math.sqrt(2)
        for a in self.actuators:
            # the least commanded RMS of the window shifted by up to half its width: the
            # tower's position is an estimate, and ramps must not look like refusals
            want = min(float(np.sqrt(np.mean(cmd[lo + d:hi + d, a - 1] ** 2)))
                       for d in (-shift, 0, shift))
            if want < s["follow_min_fraction"] * amp_rms:
                continue
            got = self.store.window(f"f{a}", k0 + lo, k0 + hi)[:, 0]
            got = got[np.isfinite(got)]
            if got.size < (hi - lo) // 2:
                continue
            rms = float(np.sqrt(np.mean(got ** 2)))
            if rms < s["follow_ratio"] * want:
                return (f"car {self.car}: the measured force of actuator {a} does not "
                        f"follow the commands ({rms:.3g} N RMS measured against "
                        f"{want:.3g} N commanded over the last {win / self.fs:.2g} s)")
        return None

    # -- after the stream ----------------------------------------------------------------
    def measured(self) -> Measured:
        """The run's forces, cabin IMU and sledge IMU, aligned over the run, gaps bridged
        linearly, and the measurement windows of the steps played undisturbed.
        Raises :class:`RunFailed` when more than ``max_gap_fraction`` is missing."""
        s, tl, store, fs = self.settings, self.tl, self.store, self.fs
        ends = [e.k0 + e.end for e in tl.entries if e.k0 is not None]
        i0 = max(tl.entries[0].k0 - int(round(s["pre_s"] * fs)), store.first_index())
        i1 = min(max(ends) + int(round(s["tail_s"] * fs)), store.newest())
        cols = [store.window("f1", i0, i1)[:, 0], store.window("f2", i0, i1)[:, 0],
                *store.window("cabin", i0, i1).T, *store.window("sledge", i0, i1).T]
        missing = max(int((~np.isfinite(c)).sum()) for c in cols)
        notes = {"samples": i1 - i0, "gaps_samples": missing,
                 "duration_s": round((i1 - i0) / fs, 3)}
        if missing > s["max_gap_fraction"] * (i1 - i0):
            raise RunFailed(f"car {self.car}: {missing} of {i1 - i0} samples missing "
                            f"(more than {s['max_gap_fraction']:.0%})")
        out = []
        for c in cols:
            bad = ~np.isfinite(c)
            if bad.any():
                good = np.flatnonzero(~bad)
                c = c.copy()
                c[bad] = np.interp(np.flatnonzero(bad), good, c[good])
            out.append(c)
        f1, f2 = out[0], out[1]
        windows = self._windows((f1, f2), i0)
        notes["windows"] = [{"actuator": w.actuator, "f_hz": w.f_hz,
                             "start_s": round(w.start / fs, 3), "n_periods": w.n_periods,
                             "amplitude_N": round(w.amplitude_N, 2)} for w in windows]
        return Measured(i0, f1, f2, np.column_stack(out[2:5]), np.column_stack(out[5:]),
                        windows, notes)

    def _windows(self, forces, i0: int) -> list[Window]:
        """The measurement window of every entry played undisturbed, from the timeline
        where the tower played it (its ``k0``): the plan's ``n_periods`` whole periods
        after the settle time and the spare period of its hold, ``guard_periods`` before
        the ramp out; indices into the measured arrays, which start at sensor index i0.

        Not the detection's windows (:func:`twin.ident.correlation.find_windows`): that
        one takes a step's hold for the longest run of periods within ``amplitude_rtol``
        of the largest, settling included, and a real drive's measured force settles too
        (the emulator's at 9 to 12 Hz rings 1 to 3 % above its steady amplitude after
        the ramp in), so whole steps went missing from the responses. The live run
        knows its steps; the disturbance check has tested each hold for a steady sine.
        """
        fs, n = self.fs, len(forces[0])
        windows = []
        for e in self.tl.entries:
            if e.disturbed or e.k0 is None:
                continue
            a, st = self.tl.steps[e.step]
            period = fs / st.f_hz
            start = e.k0 - i0 + e.hold[0] + int(round(st.settle_s * fs + period))
            stop = start + int(round(st.n_periods * period))
            if start < 0 or stop > min(n, e.k0 - i0 + e.hold[1]):
                continue  # (not measured: cannot happen for an entry checked)
            amp = float(np.sqrt(2) * np.std(forces[a - 1][start:stop]))
            # one experiment per actuator: the run plays one plan at one amplitude, and a
            # step played again after a disturbance belongs to it, not to a new sweep
            windows.append(Window(a, st.f_hz, start, st.n_periods, stop, amp,
                                  experiment=a - 1))
        windows.sort(key=lambda w: w.start)
        return windows


@dataclass(frozen=True)
class Measured:
    """A live run's measured data, aligned from sensor index ``i0``: forces f1, f2 (n,)
    N, cabin IMU ``Y`` (n, 3) and sledge IMU ``S`` (n, 6), the measurement ``windows``
    (indices into these arrays), ``notes`` for the run."""

    i0: int
    f1: np.ndarray
    f2: np.ndarray
    Y: np.ndarray
    S: np.ndarray
    windows: list[Window]
    notes: dict


class AbortWait:
    """After an abort: when the tower's ramp has passed by its own clock (``abort_ramp_s``
    + ``abort_margin_s`` of sensor time from the newest sample at the abort) and the
    measured forces are below ``abort_quiet_N``, or at ``abort_timeout_s`` of wall time,
    the run may publish ``reset``."""

    def __init__(self, store: SampleStore, settings: dict, actuators, start: int | None,
                 now_s: float):
        self.store, self.settings, self.actuators = store, settings, actuators
        self.start = self.cur = start
        fs = self.fs = store.fs  # (an abort follows commands: samples have arrived)
        self.wait = int(round((settings["abort_ramp_s"] + settings["abort_margin_s"]) * fs))
        self.last = max(int(round(FORCE_QUIET_WINDOW_S * fs)), 1)
        self.limit_s = now_s + settings["abort_timeout_s"]

    def forces(self) -> dict[str, float]:
        if self.cur is None:
            return {}
        return self.store.peak_forces_N(self.actuators, self.cur, self.last)

    def ready(self, cur: int | None, now_s: float) -> bool:
        """Reset now? ``cur``: the newest common sample index."""
        self.cur = cur
        if now_s >= self.limit_s:
            return True
        return cur is not None and self.start is not None and cur >= self.start + self.wait \
            and all(v < self.settings["abort_quiet_N"] for v in self.forces().values())

    def notes(self) -> dict:
        waited = (round((self.cur - self.start) / self.fs, 3)
                  if self.cur is not None and self.start is not None else None)
        return {"abort": {"waited_s": waited, "force_at_reset_N": self.forces()}}
