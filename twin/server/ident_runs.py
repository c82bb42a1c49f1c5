"""Identification runs of ``twin serve``: stepped sines played on a car over the bus, or
a stored recording, then the frequency responses and the gray-box fit (``twin.ident``).

A plain module (no web framework): the routes of ``POST/GET/DELETE /api/ident/runs``
call :class:`IdentRunManager`, which checks a request with
:func:`twin.server.ident_request.parse_request`. Every run works in its own thread;
:meth:`~IdentRunManager.start` returns the run object at once (status ``queued``), then
the status goes
``running -> fitting -> done``, or ends ``failed`` (with ``error``) or ``aborted``.

Live runs
---------
The protocol is :class:`twin.ident.live_run.LiveRun` (no threads, no bus: samples in,
commands and events out, tested against an in-process tower); this module is its bus
adapter: :class:`~twin.server.ident_collector.SensorCollector` puts the car's batches
into the run's :class:`~twin.ident.sample_store.SampleStore`, :meth:`IdentRunManager._stream`
wakes on new samples, publishes the commands and keeps the notes on the run.

The stepped-sine plan (:mod:`twin.ident.plan`: the requested frequencies and amplitude,
the ramps, periods and guard of ``config/ident.toml`` [plan], a settle time of
``settle_time_constants`` decay times of the slowest mode of the parameter set in force,
at least the detector's ``settle_s``, as ``twin ident synth`` does) is streamed as
actuator command batches (wire kind ``actuator_command``) on
``multi/<tower>/<car>/actuator/<i>/command``: actuator 1's plan, then actuator 2's for
``"both"`` (then both keys carry the timeline, the idle actuator zeros, so both queues of
the tower advance in step). The tower plays one setpoint per sample of its own clock and
ignores the batches' times, so the run is paced by the car's sensor clock, never by the
wall clock: the run subscribes to the car's actuator states, cabin IMU, travel and abort
keys, and keeps the commands ``lead_s`` of sensor time ahead of the newest sensor sample
(more when the car's clock runs fast against the wall, and at least the longest stall seen
so far, see ``min_lead_wall_s`` and ``lead_gap_factor``). It works the same with the
emulator at ``--speed 1`` or 5, and with a real tower.

The measured forces (actuator state, force column), the cabin IMU's ax, ay, az and the
sledge IMU's six channels are aligned by sample time (sample index = (t0_ns - first
t0_ns) / dt_ns, counted on per stream so that the header's rounded interval cannot
drift), then :func:`twin.ident.correlation.estimate` correlates every step over its
measurement window and :func:`twin.ident.fit.fit` fits c and d (through
:mod:`twin.server.ident_analysis`: the sledge IMU, and the idle actuator checked against
its own loop's answer). The windows come from the timeline, not from the detection of
steps in the data that a recording needs: each undisturbed step's plan periods after its
settle time, where the tower played it (``info["windows"]``). The detection takes a
step's hold for the periods within 1 % of its largest amplitude, and a real drive's
measured force rings above its steady amplitude after the ramp in (the emulator's by 1
to 3 % at 9 to 12 Hz, near the car's second and third modes), which left whole steps out
of the responses. Progress is the plan position of the newest sample
measured (a step played again shows its own number; ``replays`` counts them).

The tower acknowledges nothing, so where it plays the timeline is estimated: from the
newest sample at the start, then at every step by matching the measured forces to the
setpoints around the step's start (normalized cross-correlation, ``ALIGN_CONTEXT_S`` either
side, the step's ramp in ``align_search_s`` after it has passed). A busy
machine can still let the tower's queue run dry (it holds the last setpoint, then its
watchdog ramps): a step whose measured hold is not the commanded steady sine is left out
of the estimate (no window) and played again at the end, up to ``max_replays`` times.

Commands the tower refuses (car travelling, force or slew limit, an abort by someone
else) never hang a run: it fails when the car travels (travel stream above
``standstill_speed_m_s``), when the measured force does not follow the commanded one
(RMS over ``follow_window_s`` below ``follow_ratio`` of the commanded RMS for
``follow_persist_s``, at once when someone aborted the car), when the sensor data stop
for ``stall_timeout_s``, or at the run's wall-clock deadline. A run that fails while it
streams clears the tower's queue as an abort does (unless someone else aborted the car).

Abort: the run stops streaming and publishes on the car's abort key (the tower ramps the
forces to zero and refuses commands until a reset); once ``abort_ramp_s`` +
``abort_margin_s`` of sensor time have passed (the tower's ramp from its force limit) and
the measured forces are below ``abort_quiet_N``, the run publishes ``reset`` so later
runs are accepted again.

Recording runs
--------------
A stored recording in ``recordings_dir`` (an MCAP of this project, its car's streams
aligned in memory by :func:`twin.record.csv_io.aligned_columns`, or a CSV interchange
file) goes through the same
estimate and fit in the run's thread.

Results
-------
``result`` of a done run: ``responses`` (the ``twin ident frf --json`` object per
actuator), ``fit`` (the ``twin ident fit --json`` object), ``fitted`` (the fitted model's
response at the measured frequencies per actuator, ``{"actuator", "f_hz", "ax": [[re, im],
...], "ay", "az"}``, from the fit's own linearization), ``adoptable_values`` (what
:meth:`IdentRunManager.adoptable_values` returns: the fitted c and d under their
parameter keys), ``usable`` and ``unusable_reasons`` (:func:`twin.ident.usability.judge`:
adopting an unusable fit needs ``force``, :mod:`twin.server.ident_adopt`) and
``adopt_url``. NaN and infinities become None (strict JSON). When
the fit itself fails the run is ``failed`` and ``result`` keeps the responses with
``fit``, ``fitted`` and ``adoptable_values`` None.

Run settings (``config/server.toml`` [ident_runs], where every key has its value;
``cfg`` of :class:`IdentRunManager` over them). Times are sensor time unless they say
wall:

================================  =================================================
key                               meaning
================================  =================================================
``lead_s``                        commands kept this far ahead of the newest sensor
                                  sample, at least. Small: what is queued at the
                                  tower still plays when the car starts to travel
                                  (the tower checks a batch on arrival) or when
                                  this server dies (then the watchdog holds 0.2 s
                                  and ramps); an abort clears the queue. 0.1 s is
                                  10 bus batches, far above the bus latency
                                  (0.2 ms) and the sensor batching (10 ms); it is
                                  the floor on an idle machine at real time.
``min_lead_wall_s``               and at least this much wall time (at --speed 5:
                                  2.5 s of sensor time), so a process stalled by a
                                  busy machine does not let the tower's queue run
                                  dry (an underrun holds the last setpoint, then
                                  the watchdog ramps: counted in ``underruns``,
                                  the step is played again). Measured on the
                                  shared 2-core VM at load 5 to 9: the emulator's
                                  batches arrived with gaps of 0.25 s to 0.76 s
                                  (--speed 5) and 0.33 s (--speed 1)
``lead_gap_factor``               and at least this times the longest wait for new
                                  sensor samples seen so far in the run (wall), so
                                  that after the first such stall (one underrun,
                                  one replay) stalls as long are covered; the
                                  0.5 s alone let 0.7 s stalls dry every step
``max_lead_wall_s``               but never more wall time ahead than this (nor
                                  less than ``min_lead_wall_s``)
``command_batch_samples``         setpoints per command batch
``data_timeout_s``                wall: wait for the car's first sensor samples
``stall_timeout_s``               wall: fail when no new sensor sample arrives
``deadline_factor``               wall deadline: factor x plan duration ...
``deadline_margin_s``             ... + margin (the plan at real time fits twice)
``follow_window_s``               window of the force-follows check; the commanded
                                  RMS is the least over the window shifted by
                                  +-half of it (the tower's start is estimated)
``follow_ratio``                  measured RMS below this x commanded RMS: refused
``follow_min_fraction``           check only windows whose commanded RMS exceeds
                                  this fraction of the amplitude's RMS (not ramps)
``follow_persist_s``              wall: a refusal counts when it lasts this long (a
                                  stalled command stream recovers; an abort seen
                                  on the abort key counts at once)
``align_search_s``                where the tower played a step is looked for this
                                  far either side of the estimate (at most 0.4 of
                                  the shortest step); done once the measured data
                                  reach this far past ``ALIGN_CONTEXT_S`` (1.5 s)
                                  after the step's ramp in
``disturbance_rtol``              a step's measured hold that leaves more than this
                                  fraction of the amplitude off a steady sine (or
                                  whose amplitude is off by a fifth) is disturbed:
                                  left out and played again at the end
``max_replays``                   disturbed steps played again per run, at most
``standstill_speed_m_s``          the tower refuses commands above this speed
``tail_s``                        measured after the last command (ramped to zero)
``pre_s``                         kept before the first command
``abort_ramp_s``                  the tower's ramp to zero from its force limit
``abort_margin_s``                waited on top of it before the reset (sensor
                                  time from the newest sample seen at the abort)
``abort_quiet_N``                 and until the measured forces (last 50 ms) are
                                  below this
``abort_timeout_s``               wall: reset after this at the latest
``max_gap_fraction``              missing samples (bridged linearly) allowed
``max_steps``                     steps per actuator a request may ask for
``max_amplitude_N``               larger amplitudes are refused at the request: the
                                  tower's force limit (the scenarios' safety
                                  ``force_limit_N``); it would refuse them anyway
``max_runs_kept``                 finished runs kept (oldest forgotten first)
================================  =================================================
"""

from __future__ import annotations

import copy
import itertools
import logging
import threading
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.bus import wire
from twin.bus.keys import CarKeys
from twin.bus.stream import BatchPublisher, DropLog
from twin.errors import InputError
from twin.ident.live_run import AbortWait, LiveRun, RunFailed, check_standstill
from twin.ident.timeline import Timeline, live_plan
from twin.ident.usability import verdict as usability_verdict
from twin.jsonsafe import json_safe
from twin.server.ident_collector import SensorCollector
from twin.server.ident_request import RunSpec, parse_request, run_settings
from twin.server.timestamps import utc_iso

log = logging.getLogger("twin.server.ident_runs")


ACTIVE = ("queued", "running")
FINAL = ("done", "failed", "aborted")
CHANNELS = ("ax", "ay", "az")

_COMMAND = wire.KIND_BY_NAME["actuator_command"]


FITTED_POINTS = 200  # the fitted curve of the Bode plot: log-spaced points, and the measured


def fitted_grid_hz(measured_hz: np.ndarray) -> np.ndarray:
    """Where to draw the fitted response: a dense log grid a little beyond the measured
    band (so a resonance between two steps shows), and the measured frequencies."""
    lo, hi = float(np.min(measured_hz)) / 1.25, float(np.max(measured_hz)) * 1.25
    return np.unique(np.concatenate([np.geomspace(lo, hi, FITTED_POINTS), measured_hz]))


class RunConflict(Exception):  # noqa: N818 (the name the server uses)
    """A live run is already active on that car, or the run is not in the state asked
    for (e.g. adopting a run that is not done). The API answers 409."""


class UnknownRunError(KeyError):
    """No run with that id (the API answers 404)."""

    def __str__(self) -> str:
        return f"no identification run {self.args[0]!r}"


class _RunAbortedError(Exception):
    """A run ends ``aborted``."""


def _utc_now() -> str:
    """Run times to the millisecond (a run's steps are seconds apart)."""
    return utc_iso(timespec="milliseconds")


@dataclass
class Run:
    """One identification run; :meth:`to_dict` is the API's run object."""

    id: str
    request: RunSpec
    status: str = "queued"
    progress: dict = field(default_factory=dict)
    created_utc: str = field(default_factory=_utc_now)
    started_utc: str | None = None
    finished_utc: str | None = None
    error: str | None = None
    result: dict | None = None
    info: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    adoptable: dict | None = None
    abort_event: threading.Event = field(default_factory=threading.Event)
    send_lock: threading.Lock = field(default_factory=threading.Lock)
    state_lock: threading.Lock = field(default_factory=threading.Lock)
    thread: threading.Thread | None = None
    streaming: bool = False          # commands may reach the tower (set under send_lock)
    abort_published: bool = False
    reset_done: bool = False

    def note(self, **values) -> None:
        """Add to ``info`` (rebound, never changed in place: readers copy it freely)."""
        self.info = {**self.info, **values}

    def set_status(self, status: str) -> None:
        """A working status (running, fitting); never over a final one."""
        with self.state_lock:
            if self.status not in FINAL:
                self.status = status

    def finish(self, status: str, error: str | None = None) -> None:
        """The final status, once: the first of the thread and an abort wins."""
        with self.state_lock:
            if self.status in FINAL:
                return
            # the status last: a reader (to_dict, without the lock) that sees a final
            # status sees its error and time too
            self.error = error
            self.finished_utc = _utc_now()
            self.status = status

    def to_dict(self, full: bool = True) -> dict:
        r = self.request
        out = {"id": self.id, "car": r.car, "source": r.source, "actuator": r.actuator,
               "status": self.status, "progress": dict(self.progress),
               "created_utc": self.created_utc, "started_utc": self.started_utc,
               "finished_utc": self.finished_utc, "error": self.error,
               "request": r.to_dict(), "info": copy.deepcopy(self.info),
               "warnings": list(self.warnings)}
        if self.result is None:
            out["result"] = None
        elif full:
            out["result"] = self.result
        else:  # the list: the fitted values, not the arrays
            fit = self.result["fit"] or {}
            out["result"] = {"params": fit.get("params"), "modes": fit.get("modes"),
                             "usable": self.result.get("usable"),
                             "adopt_url": self.result["adopt_url"]}
        return out


class IdentRunManager:
    """Identification runs: live on a car over the bus, or on a stored recording.

    Parameters
    ----------
    session : zenoh session or None
        An open session on the bus of the cars; None: recording runs only.
    params_provider : callable
        ``params_provider()`` returns the :class:`twin.params.Params` in force; a run takes
        it when it is requested (geometry, masses and the fit's start).
    ident_cfg : dict
        ``twin.ident.load_config()`` (sections plan, detect, fit), maybe with sections
        changed (e.g. a shorter detect/plan settle time).
    recordings_dir : path or None
        Where stored recordings live (``recording`` names a file in it).
    cfg : dict or None
        Run settings over the server config's [ident_runs] (see the module docstring).
    store : twin.server.run_store.RunStore or None
        Where finished runs are kept over a restart (None: in memory only).
    """

    def __init__(self, session, params_provider, ident_cfg: dict,
                 recordings_dir: str | Path | None, cfg: dict | None = None, store=None):
        self.session = session
        self.params_provider = params_provider
        self.ident_cfg = copy.deepcopy(ident_cfg)
        self.recordings_dir = Path(recordings_dir) if recordings_dir is not None else None
        self.settings = run_settings(cfg)
        self._runs: dict[str, Run] = {}
        self.store = store
        kept = store.load() if store is not None else []
        self._runs.update((r.id, r) for r in kept)
        self._lock = threading.Lock()
        self._ids = itertools.count(store.next_number(kept) if store is not None else 1)
        self._closed = False

    # -- the API -------------------------------------------------------------------------
    def start(self, request: dict) -> dict:
        """Check ``request`` and start the run; its object (status ``queued``) at once.

        Raises :class:`InputError` (bad request, 422) or :class:`RunConflict` (a live run
        is active on that car, 409).
        """
        req = parse_request(request, self.ident_cfg, self.recordings_dir, self.settings,
                            live_ok=self.session is not None)
        with self._lock:
            if self._closed:
                raise RunConflict("the identification runs are shut down")
            if req.source == "live":
                for other in self._runs.values():
                    if (other.request.source == "live" and other.request.car == req.car
                            and other.status in ACTIVE):
                        raise RunConflict(f"car {req.car}: run {other.id} is {other.status}; "
                                          "abort it or wait until it ends")
            params = self.params_provider()
            run = Run(f"r{next(self._ids)}", req)
            n = len(req.frequencies_hz) * len(req.actuators) if req.source == "live" else 3
            run.progress = {"step": 0, "of": n, "f_hz": None}
            self._runs[run.id] = run
            self._forget_old()
            target = self._live if req.source == "live" else self._recording
            run.thread = threading.Thread(target=self._work, args=(run, target, params),
                                          name=f"ident-run-{run.id}", daemon=True)
            out = run.to_dict()
            run.thread.start()
        return out

    def get(self, run_id: str) -> dict:
        """The run object (with the result's arrays, shared: read only);
        :class:`UnknownRunError` if none."""
        return self._run(run_id).to_dict()

    def list(self) -> list[dict]:
        """All kept runs, oldest first, without the big arrays."""
        with self._lock:
            runs = list(self._runs.values())
        return [r.to_dict(full=False) for r in runs]

    def abort(self, run_id: str, timeout_s: float | None = None) -> dict:
        """Abort a run; the run object afterwards (status ``aborted``).

        A live run that may have commanded the tower stops streaming and publishes on the
        car's abort key at once; the call returns once the run has waited the tower's ramp
        and published ``reset`` (at most ``timeout_s``, default abort_timeout_s + 5 s). A
        queued or fitting run, or a recording run, is marked aborted at once (a fit in
        progress finishes in the background and is thrown away). A finished run is left
        as it is.
        """
        run = self._run(run_id)
        with run.send_lock:
            if run.status in FINAL:
                return run.to_dict()
            run.abort_event.set()
            if run.streaming and not run.abort_published:
                self._publish_abort(run)
            if not run.streaming:
                run.finish("aborted")
        if run.thread is not None and run.thread is not threading.current_thread():
            limit = timeout_s if timeout_s is not None else \
                self.settings["abort_timeout_s"] + 5.0
            run.thread.join(limit)
        return run.to_dict()

    def adoptable_values(self, run_id: str) -> dict:
        """The fitted values as parameter-key updates, ``{"bearing.c_Nm_per_rad": [..],
        "bearing.d_Nms_per_rad": [..]}``; :class:`RunConflict` unless the run is done."""
        run = self._run(run_id)
        if run.status != "done" or run.adoptable is None:
            raise RunConflict(f"run {run_id} is {run.status}, not done: nothing to adopt")
        return copy.deepcopy(run.adoptable)

    def note_adopted(self, run_id: str, record: dict) -> None:
        """Keep an adoption of the run's fit in its ``info["adopted"]`` (a list: a run may
        be adopted again after another set was activated)."""
        run = self._run(run_id)
        run.note(adopted=run.info.get("adopted", []) + [dict(record)])
        if self.store is not None:
            self.store.save(run)

    def close(self, timeout_s: float = 10.0) -> None:
        """Abort the runs still at work and wait for their threads (at most ``timeout_s``)."""
        with self._lock:
            self._closed = True
            runs = list(self._runs.values())
        for run in runs:
            if run.status not in FINAL:
                self.abort(run.id, timeout_s=timeout_s)

    # -- internals -----------------------------------------------------------------------
    def _run(self, run_id: str) -> Run:
        with self._lock:
            run = self._runs.get(run_id)
        if run is None:
            raise UnknownRunError(run_id)
        return run

    def _forget_old(self) -> None:
        done = [r for r in self._runs.values() if r.status in FINAL]
        excess = len(self._runs) - self.settings["max_runs_kept"]
        for r in done[:max(excess, 0)]:
            del self._runs[r.id]
            if self.store is not None:
                self.store.delete(r.id)

    def _work(self, run: Run, target, params) -> None:
        t0 = time.monotonic()
        status, error = "failed", "interrupted"
        try:
            if run.abort_event.is_set():
                raise _RunAbortedError
            run.started_utc = _utc_now()
            run.set_status("running")
            target(run, params)
            status, error = "done", None
        except _RunAbortedError:
            status, error = "aborted", None
        except (RunFailed, InputError) as exc:
            log.warning("identification run %s failed: %s", run.id, exc)
            status, error = "failed", str(exc)
        except Exception as exc:  # a bug: keep the server up, say what happened
            log.error("identification run %s: %s", run.id, traceback.format_exc())
            status, error = "failed", f"internal error: {type(exc).__name__}: {exc}"
        finally:
            # the wall time before the final status: a reader that sees it sees the time
            run.note(wall_s=round(time.monotonic() - t0, 3))
            run.finish(status, error)
            if self.store is not None:  # kept over a restart of the server
                self.store.save(run)

    def _publish_abort(self, run: Run) -> None:
        keys = CarKeys.parse(run.request.car)
        self.session.put(keys.abort, b"abort")
        run.abort_published = True

    # -- estimate and fit ----------------------------------------------------------------
    def _analyse(self, run: Run, params, f1, f2, Y, fs_hz: float, where: str,
                 windows=None, sledge=None) -> None:
        """Responses and fit; ``windows`` (a live run's, from its timeline) or None: the
        detection finds the steps in the data (a recording). ``sledge``: the sledge IMU
        (n, 6), aligned with the forces, or None. A live run checks its idle actuator
        against that actuator's own loop (:func:`twin.server.ident_analysis.check_idle`)."""
        from twin.ident.fit import C_KEY, D_KEY, fit
        from twin.server import ident_analysis

        detect = self.ident_cfg["detect"]
        if windows is not None:
            run.note(idle=ident_analysis.check_idle(
                windows, (f1, f2), fs_hz, detect["other_actuator_max_ratio"], where))
        run.note(sledge_imu=sledge is not None and ident_analysis.estimate_accepts_sledge())
        responses = ident_analysis.estimate(f1, f2, Y, fs_hz, detect, where, windows, sledge,
                                            idle_checked=windows is not None)
        responses = [r for r in responses if r.actuator in run.request.actuators]
        if not responses:
            raise RunFailed(f"{where}: no steps of actuator {run.request.actuator} found")
        if run.abort_event.is_set():
            raise _RunAbortedError
        run.set_status("fitting")
        if run.request.source == "recording":
            run.progress = {"step": 3, "of": 3, "f_hz": None, "stage": "fitting"}
        try:
            result = fit(responses, params, self.ident_cfg["fit"])
        except Exception as exc:
            # keep what was measured: a fit can be tried again on it (twin ident fit)
            run.result = json_safe({"responses": [r.to_dict() for r in responses],
                                     "fit": None, "fitted": None, "adoptable_values": None,
                                     "adopt_url": None})
            steps = ", ".join(f"{f:.4g}" for r in responses for f in r.f_hz)
            if not isinstance(exc, InputError):
                log.error("identification run %s: the fit: %s", run.id,
                          traceback.format_exc())
            raise RunFailed(f"{where}: the fit failed on the responses at {steps} Hz "
                                  f"({type(exc).__name__}: {exc}); the responses are in "
                                  "the result") from None
        if run.abort_event.is_set():
            raise _RunAbortedError
        fitted = []
        for r in responses:
            f_hz = fitted_grid_hz(r.f_hz)
            H = result.model.curve(result.c, result.d, r, f_hz)
            item = {"actuator": r.actuator, "experiment": r.experiment, "f_hz": f_hz.tolist()}
            for k, ch in enumerate(CHANNELS):
                item[ch] = np.column_stack([H[:, k].real, H[:, k].imag]).tolist()
            fitted.append(item)
        run.adoptable = {C_KEY: [float(v) for v in result.c],
                         D_KEY: [float(v) for v in result.d]}
        run.warnings = run.warnings + list(result.warnings)
        fit_dict = json_safe(result.to_dict())
        judged = usability_verdict(fit_dict, params, self.ident_cfg)
        run.result = json_safe({
            "responses": [r.to_dict() for r in responses], "fit": fit_dict,
            "fitted": fitted, "adoptable_values": copy.deepcopy(run.adoptable),
            "usable": judged["usable"], "unusable_reasons": judged["reasons"],
            "adopt_url": f"/api/ident/runs/{run.id}/adopt"})

    # -- recording runs --------------------------------------------------------------------
    def _recording(self, run: Run, params) -> None:
        from twin.ident.records import from_columns
        from twin.interchange import read_csv
        from twin.server.ident_analysis import recording_sledge

        req = run.request
        run.progress = {"step": 1, "of": 3, "f_hz": None, "stage": "reading"}
        path = req.recording_path
        if path.suffix.lower() == ".mcap":
            from twin.record.csv_io import aligned_columns
            columns = aligned_columns(path, req.car).columns
        else:
            columns = read_csv(path).columns
        data = from_columns(columns, str(path))
        sledge = recording_sledge(columns)
        if run.abort_event.is_set():
            raise _RunAbortedError
        run.note(samples=int(len(data.f1)), fs_hz=data.fs_hz,
                 duration_s=round(len(data.f1) / data.fs_hz, 3))
        run.progress = {"step": 2, "of": 3, "f_hz": None, "stage": "estimating"}
        self._analyse(run, params, data.f1, data.f2, data.Y, data.fs_hz, req.recording,
                      sledge=sledge)

    # -- live runs -----------------------------------------------------------------------
    def _live(self, run: Run, params) -> None:
        s = self.settings
        req = run.request
        keys = CarKeys.parse(req.car)
        drops = DropLog()
        coll = SensorCollector(self.session, keys, drops)
        pubs: dict[int, BatchPublisher] = {}
        try:
            first = coll.wait_first(s["data_timeout_s"], run.abort_event)
            if run.abort_event.is_set():
                raise _RunAbortedError
            if first is None:
                raise RunFailed(
                    f"car {req.car}: no sensor data within {s['data_timeout_s']} s "
                    f"(missing: {', '.join(coll.missing())}); is the car on the "
                    "bus?")
            store = coll.store
            fs = store.fs
            run.note(fs_hz=fs)
            check_standstill(store.speed_m_s, s["standstill_speed_m_s"], req.car, "travels")
            if max(req.frequencies_hz) >= fs / 4:
                raise RunFailed(
                    f"car {req.car}: samples at {fs:.6g} Hz: frequencies must stay "
                    f"below fs/4 = {fs / 4:.6g} Hz")
            plan = live_plan(req.frequencies_hz, req.amplitude_N, params, self.ident_cfg)
            if run.abort_event.is_set():
                raise _RunAbortedError
            tl = Timeline(plan, req.actuators, fs)
            run.note(plan={"steps": len(tl.steps), "duration_s": round(len(tl.cmd) / fs, 3),
                           "settle_s": plan.steps[0].settle_s})
            for a in req.actuators:
                pubs[a] = BatchPublisher(self.session, keys.actuator_command(a), _COMMAND)
            live = LiveRun(tl, store, s, req.car, keys.abort, req.actuators,
                           req.amplitude_N, time.monotonic())
            try:
                self._stream(run, coll, live, pubs)
            except RunFailed:
                # clear what the tower still has queued (up to the lead), unless someone
                # else aborted the car: their abort is theirs to reset
                with run.send_lock:
                    if run.streaming and not run.abort_published and not store.abort_seen:
                        self._publish_abort(run)
                raise
            finally:
                with run.send_lock:
                    run.streaming = False
                    published = run.abort_published
                if published:  # by abort(), maybe just as the stream ended
                    self._abort_sequence(run, coll)
            if run.abort_event.is_set():
                raise _RunAbortedError
            measured = live.measured()
            run.note(**measured.notes)
        finally:
            for p in pubs.values():
                p.undeclare()
            coll.close()
            run.note(drops={f"{k}: {r}": n for (k, r), n in drops.counts.items()})
        self._analyse(run, params, measured.f1, measured.f2, measured.Y, fs, f"car {req.car}",
                      measured.windows, measured.S)

    def _stream(self, run: Run, coll: SensorCollector, live: LiveRun, pubs) -> None:
        """Drive the protocol (:class:`twin.ident.live_run.LiveRun`) on the bus: wake on
        new samples (or every 50 ms), publish its commands while the run is not aborted,
        and keep its notes, warnings and progress on the run."""
        newest = coll.newest()
        while True:
            newest = coll.wait_newer(newest, 0.05)
            if run.abort_event.is_set():
                raise _RunAbortedError  # the caller waits the tower's ramp and resets
            tick = live.advance(newest, time.monotonic())
            for cmd in tick.commands:
                with run.send_lock:
                    if run.abort_event.is_set():
                        break
                    run.streaming = True
                    for a, pub in pubs.items():
                        pub.publish(cmd.t0_ns, cmd.dt_ns, cmd.setpoints[:, a - 1:a])
            if tick.notes:
                run.note(**tick.notes)
            if tick.warnings:
                run.warnings = run.warnings + tick.warnings
            run.progress = tick.progress
            if tick.done:
                return

    def _abort_sequence(self, run: Run, coll: SensorCollector) -> None:
        """Abort published (by :meth:`abort`): wait the tower's ramp, then reset
        (:class:`twin.ident.live_run.AbortWait`)."""
        if run.reset_done:
            return
        cur = coll.newest()
        wait = AbortWait(coll.store, self.settings, run.request.actuators, cur,
                         time.monotonic())
        while not wait.ready(cur, time.monotonic()):
            cur = coll.wait_newer(cur, 0.05)
        self.session.put(CarKeys.parse(run.request.car).abort, b"reset")
        run.reset_done = True
        run.note(**wait.notes())
