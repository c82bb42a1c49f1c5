"""``twin live``: the running twin on the bus.

It subscribes to the sensor streams of every car matched by a key expression (for
example ``multi/rottweil/*``), and for each car aligns the streams, estimates the
sledge motion, steps the 3-DOF model on the measured forces, and publishes on
``twin/<tower>/<car>/``: ``output/imu/cabin`` (what the cabin IMU should read and the
residual, measured minus predicted, side by side in one batch a block:
:data:`twin.bus.wire.TWIN_OUTPUT`) and ``health`` (JSON, every ``health_period_s``:
latency, lag, gaps, drops, bridged samples).

zenoh puts the batches of each subscription in a ring channel, with no Python on its
network threads; one thread takes them from every channel, decodes and checks each and
steps its car, so a slow step never blocks the network. That thread never waits for a
message: it polls the channels, takes everything queued in one go, and pauses for
:data:`POLL_BUSY_S` between rounds that found nothing. A wake-up is what a batch costs
most (about 30 us of CPU on the machines measured, three times the batch's handling),
and a wake-up per batch, or a Python callback (zenoh runs each in a thread of its own,
one per car in a sharded worker, each waiting for the interpreter lock), cost more than
the twin itself. A channel that overflows (the twin fell :data:`RING_CAPACITY` batches
behind) loses its oldest batches, which the stream guard counts and logs as a gap and
the aligner bridges. The outputs of a round go out together (:data:`OUTBOX_WAIT_S`): a
put right after another costs a quarter of one after a car's step. Bad messages are
counted and logged once per key and reason (see :mod:`twin.bus.stream`); gaps and
stopped sensors are bridged by the aligner and reported, never fatal.

Each car's twin is supervised: an exception while building or stepping it (no static
equilibrium for a new set, a bug) marks that car ``failed`` with the reason (its
health's ``status`` and ``reason``) and its batches are set aside; the worker thread and
the other cars go on. A new parameter set (:meth:`LiveTwin.set_params`) or
:meth:`LiveTwin.restart` builds the car's twin again. A sensor stream whose publisher
started again (a restarted tower or emulator, whose clock starts again: another source
id, or a sequence number that jumps back, :func:`twin.bus.stream.seq_gap`) restarts the
car's twin on the new stream instead of refusing it as time running backwards or as
batches far ahead of the old stream.
"""

from __future__ import annotations

import contextlib
import json
import logging
import threading
import time
from collections import deque
from dataclasses import dataclass, field

import numpy as np

from twin import params as params_mod
from twin.bus import wire
from twin.bus.keys import SENSOR_PATHS, CarKeys, parse_sensor_key
from twin.bus.stream import BatchPublisher, DropLog, StreamGuard, source_of
from twin.live import faults, params_bus
from twin.live.car import CarTwin

log = logging.getLogger("twin.live")

DRAIN_MAX = 500  # batches taken from one channel in a round: no car starves the rest
RING_CAPACITY = {"car": 4096, "selector": 100_000}  # batches: a car's 8 s, or many cars'
POLL_BUSY_S = 0.0003  # the pause after a round that found nothing, while data flow
POLL_IDLE_S = 0.01  # ... and once nothing has come for IDLE_AFTER_S
# how long a stepped output may wait to be published with the next ones: a put right
# after another costs a quarter of one after a car's step (zenoh's structures are still
# in the cache, and its sending thread wakes once for the lot)
OUTBOX_WAIT_S = 0.0005
IDLE_AFTER_S = 0.5
MAX_ROUTES = 100_000  # parsed sensor keys kept (20 000 cars' five streams)
LATENCY_WINDOW = 2000  # outputs (20 s at 100 batches/s) behind the health's latency figures
# a car's sensor streams by key (under multi/<tower>/<car>/), or one car frame a block
STREAM_OF_KEY = {path: stream for stream, path in SENSOR_PATHS.items()}


@dataclass
class CarRuntime:
    keys: CarKeys
    twin: CarTwin | None  # None: it could not be built (the car is failed)
    pub_output: BatchPublisher
    pub_health: object
    guards: dict = field(default_factory=dict)
    # the health's latency figures cover the newest outputs; a day-long run stays bounded
    latencies_s: deque = field(default_factory=lambda: deque(maxlen=LATENCY_WINDOW))
    last_arrival_s: float = 0.0
    newest_sensor_ns: int = 0
    processed_ns: int = 0
    outputs: int = 0
    dt_ns: int = 0
    status: str = "running"  # or "failed" (then ``reason`` says why)
    reason: str | None = None
    failures: int = 0
    restarts: int = 0  # twins built again: new parameters, a restart, a restarted stream

    def fail(self, exc: BaseException, where: str) -> None:
        self.status = "failed"
        self.reason = f"{where}: {type(exc).__name__}: {exc}"
        self.failures += 1


class LiveTwin:
    """Follows the cars matched by ``selector`` (``multi/<tower>/<car>`` with wildcards)."""

    def __init__(self, session, selector: str = "multi/*/*", params=None,
                 max_wait_samples: int = 40, health_period_s: float = 1.0,
                 on_output=None, follows=None, worker_id: str | None = None):
        """``follows``: None to follow every car of ``selector`` (one subscription on
        it); else a predicate on a car's key base, and the caller names the cars it
        follows (:meth:`follow` and :meth:`drop`: a sharded worker,
        :mod:`twin.live.worker`, whose id ``worker_id`` each car's health names)."""
        self.session = session
        self.follows = follows
        self.worker_id = worker_id
        self.on_output = on_output  # called as on_output(car_base, TwinOutput, travel rows)
        self.selector = selector.rstrip("/")
        self.params = params if params is not None else params_mod.load()
        self.params_identity = params_bus.identity(self.params)  # what the health names
        self.max_wait = max_wait_samples
        self.health_period_s = health_period_s
        self.drops = DropLog()
        self.cars: dict[str, CarRuntime] = {}
        self._routes: dict[str, tuple[CarKeys, str] | None] = {}
        # work for the stepping thread between two batches: parameter sets, restarts,
        # subscriptions to undeclare (a deque: appending needs no lock)
        self._control: deque = deque()
        self._inputs: dict[str, object] = {}  # key expression -> its subscriber
        self._inputs_lock = threading.Lock()
        self._polled: tuple = ()  # the subscribers the stepping thread polls
        # outputs stepped and not published yet, oldest first: (car, output, arrival of
        # its newest batch, when it was stepped), perf_counter times
        self._outbox: list[tuple[CarRuntime, object, float, float]] = []
        self.stop_event = threading.Event()
        self._stop_by = float("inf")  # perf_counter time the draining must end by
        self.worker = threading.Thread(target=self._work, name="twin-live", daemon=True)
        if follows is None:
            self._subscribe(f"{self.selector}/**", RING_CAPACITY["selector"])
        self.worker.start()

    # ---- subscriptions: declared by any thread, polled by the stepping thread ---------
    def follow(self, base: str) -> None:
        """Take the sensor batches of car ``base`` (``multi/<tower>/<car>``: a sharded
        worker's car); :meth:`drop` ends it."""
        self._subscribe(f"{base}/**", RING_CAPACITY["car"])

    def _subscribe(self, key_expr: str, capacity: int) -> None:
        """Take the batches of ``key_expr`` through a ring channel of ``capacity``."""
        import zenoh
        sub = self.session.declare_subscriber(key_expr, zenoh.handlers.RingChannel(capacity))
        with self._inputs_lock:
            old = self._inputs.pop(key_expr, None)
            self._inputs[key_expr] = sub
            self._polled = tuple(self._inputs.values())
        if old is not None:
            self._do(lambda: self._undeclare(old))

    def _unsubscribe(self, key_expr: str) -> None:
        """Stop taking ``key_expr``'s batches (what its channel still holds goes with it)."""
        with self._inputs_lock:
            sub = self._inputs.pop(key_expr, None)
            self._polled = tuple(self._inputs.values())
        if sub is not None:
            # on the stepping thread, so that it never polls a channel already gone
            self._do(lambda: self._undeclare(sub))

    def _forget(self, sub) -> None:
        with self._inputs_lock:
            self._inputs = {k: v for k, v in self._inputs.items() if v is not sub}
            self._polled = tuple(self._inputs.values())

    @staticmethod
    def _undeclare(sub) -> None:
        with contextlib.suppress(Exception):  # the session may already be closed
            sub.undeclare()

    def _do(self, item) -> None:
        """Run ``item()`` on the stepping thread, between two batches."""
        self._control.append(item)

    def take(self, key: str, payload: bytes, source: bytes | None, arrival_s: float) -> None:
        """A batch that arrived on ``key``: route it to its car and stream, then
        :meth:`handle` it."""
        self._take(key, payload, source, arrival_s)
        self._send_outputs()

    def _take(self, key: str, payload: bytes, source: bytes | None, arrival_s: float) -> None:
        """:meth:`take` with the output left in the outbox (:meth:`_send_outputs`)."""
        route = self._routes.get(key, False)
        if route is False:
            route = self._route(key)
        if route is None:
            return  # commands, abort and other keys are not the twin's input
        car_keys, stream = route
        self._handle(car_keys, stream, key, payload, arrival_s, source)

    def _route(self, key: str) -> tuple[CarKeys, str] | None:
        """The car and stream of a sensor key (None: not one of the twin's inputs), parsed
        once per key: a car's keys repeat a hundred times a second."""
        parsed = parse_sensor_key(key)
        stream = STREAM_OF_KEY.get(parsed[1]) if parsed is not None else None
        route = (parsed[0], stream) if stream is not None else None
        if len(self._routes) >= MAX_ROUTES:  # keys of no car's streams must not pile up
            self._routes.clear()
        self._routes[key] = route
        return route

    # ---- worker thread ----------------------------------------------------------------
    def _car(self, car_keys: CarKeys, dt_ns: int) -> CarRuntime:
        rt = self.cars.get(car_keys.base)
        if rt is None:
            rt = CarRuntime(
                car_keys, None,
                BatchPublisher(self.session, car_keys.output, wire.TWIN_OUTPUT),
                self.session.declare_publisher(car_keys.health), dt_ns=dt_ns)
            self.cars[car_keys.base] = rt
            self._build(rt, "starting its twin")
            log.info("following %s", car_keys.base)
        return rt

    def _build(self, rt: CarRuntime, why: str) -> None:
        """A fresh twin of the car on the set in force; failed (with the reason) if the
        model cannot be built on it."""
        try:
            rt.twin = CarTwin(self.params, rt.dt_ns, self.max_wait)
        except Exception as exc:
            rt.twin = None
            self._failed(rt, exc, why)
            return
        if rt.status == "failed":
            log.warning("%s: the twin runs again (%s)", rt.keys.base, why)
        rt.status, rt.reason = "running", None

    def _failed(self, rt: CarRuntime, exc: BaseException, where: str) -> None:
        rt.fail(exc, where)
        log.error("%s: the twin failed (%s); the other cars go on; a new parameter set "
                  "or POST /api/cars/%s/restart starts it again", rt.keys.base, rt.reason,
                  rt.keys.name)

    def _work(self) -> None:
        next_health = time.perf_counter() + self.health_period_s
        last_data = 0.0
        while True:
            took = self._round()
            now = time.perf_counter()
            if took:
                last_data = now
            elif self.stop_event.is_set():
                break  # closing, and nothing is left
            if now >= self._stop_by:
                break  # closing, and the time to drain is over
            if now >= next_health:
                try:
                    self.publish_health()
                except Exception:
                    log.exception("the live twin's health")
                next_health = now + self.health_period_s
            if not took:
                time.sleep(POLL_IDLE_S if now - last_data > IDLE_AFTER_S else POLL_BUSY_S)
        with self._inputs_lock:
            subs, self._inputs, self._polled = list(self._inputs.values()), {}, ()
        for sub in subs:
            self._undeclare(sub)

    def _round(self) -> int:
        """The control items, then up to ``DRAIN_MAX`` batches of each channel: how many
        items were handled. Each batch steps its car at once, so the twin's output
        blocks follow the sensor blocks whatever the arrival timing: a replay reproduces
        a live run bit for bit (the sledge-motion estimate starts its high-passes on the
        first block's mean)."""
        taken = 0
        while self._control:
            taken += 1
            try:
                self._control.popleft()()
            except Exception:  # never the end of the thread that steps every car
                log.exception("the live twin's worker: a control item failed")
        for sub in self._polled:
            for _ in range(DRAIN_MAX):
                try:
                    sample = sub.try_recv()
                except Exception:  # a channel zenoh closed: the others go on
                    log.exception("the live twin's worker: a subscription failed; it is "
                                  "polled no more")
                    self._forget(sub)
                    break
                if sample is None:
                    break
                taken += 1
                try:
                    self._take(str(sample.key_expr), sample.payload.to_bytes(),
                               source_of(sample), time.perf_counter())
                except Exception:  # never the end of the thread that steps every car
                    log.exception("the live twin's worker: a batch failed")
                if self._outbox and time.perf_counter() - self._outbox[0][3] > OUTBOX_WAIT_S:
                    self._send_outputs()
        self._send_outputs()
        return taken

    def handle(self, car_keys: CarKeys, stream: str, key: str, payload: bytes,
               arrival_s: float, source: bytes | None = None) -> None:
        """Check one batch, add it to its car's twin, step the car over what that
        releases and publish the output (the worker thread's work for a queued batch; a
        caller may feed batches by hand)."""
        self._handle(car_keys, stream, key, payload, arrival_s, source)
        self._send_outputs()

    def _handle(self, car_keys: CarKeys, stream: str, key: str, payload: bytes,
                arrival_s: float, source: bytes | None = None) -> None:
        base = car_keys.base
        if self.follows is not None and not self.follows(base):
            return  # queued before the car went to another worker
        rt = self.cars.get(base)
        guard = rt.guards.get(key) if rt else None
        if guard is None:
            guard = StreamGuard(key, self.drops, wire.STREAM_KIND[stream])
        batch, restarted = guard.receive(payload, source)
        if restarted:
            # the source started again (its clock with it): a new twin on the new stream
            log.warning("%s: %s comes from a publisher that started again (its batch %d "
                        "is the first to arrive): the twin restarts on it", base, key,
                        guard.last_seq)
            rt.guards.clear()
            if rt.status == "running":  # a failed car waits for a restart
                rt.restarts += 1
                self._build(rt, "restarting on a restarted stream")
        if batch is None:
            if rt is not None:
                rt.guards[key] = guard
            return
        rt = self._car(car_keys, batch.dt_ns)
        rt.guards[key] = guard
        if batch.dt_ns != rt.dt_ns:
            self.drops.add(key, "wrong rate", f"{batch.dt_ns} ns, car runs at "
                           f"{rt.dt_ns} ns")
            return
        if rt.status == "failed" or rt.twin is None:
            rt.last_arrival_s = arrival_s  # data arrive; the twin is what is down
            return  # set aside until the car's twin is started again
        # batches lost on the way just before this one (a link that was down)
        after_gap = guard.last_gap > 0
        try:
            self._add(rt, stream, key, batch, arrival_s, after_gap)
        except Exception as exc:
            self._failed(rt, exc, "stepping")

    def _add(self, rt: CarRuntime, stream: str, key: str, batch, arrival_s: float,
              after_gap: bool = False) -> None:
        base = rt.keys.base
        try:
            rt.twin.add(stream, batch.t0_ns, batch.data)
        except OverflowError:
            self.drops.add(key, "far ahead", f"batch at {batch.t0_ns} ns beyond the buffer")
            if not after_gap:
                return  # one stream's time is off: the batch is set aside
            # the data resume after a break longer than the twin's buffer can bridge (the
            # bus was down, a router restarted): the twin starts again on them, as on a
            # restarted stream; before, every later batch was far ahead too, for ever
            log.warning("%s: %s resumes %.1f s after its last batch, more than the twin "
                        "can bridge: the twin restarts on it", base, key,
                        (batch.t0_ns - rt.newest_sensor_ns) * 1e-9)
            rt.restarts += 1
            self._build(rt, "restarting after a break in the data")
            if rt.twin is None:
                return
            rt.twin.add(stream, batch.t0_ns, batch.data)
        rt.newest_sensor_ns = max(rt.newest_sensor_ns, batch.t_end_ns)
        rt.last_arrival_s = arrival_s
        self._outputs(rt, arrival_s)

    def _outputs(self, rt: CarRuntime, arrival_s: float) -> None:
        """Step the car over what its aligner releases (one output at most: a step takes
        every sample released) and put the output in the outbox; ``arrival_s`` is the
        newest batch's arrival."""
        faults.check("car_step", rt.keys.base)  # a no-op unless TWIN_FAULT_INJECT (tests)
        out = rt.twin.process()
        if out is None:
            return
        self._outbox.append((rt, out, arrival_s, time.perf_counter()))

    def _send_outputs(self) -> None:
        """Publish the outbox's outputs, oldest first; the latency counts from the
        arrival of the newest batch each needed to the publication."""
        outbox, self._outbox = self._outbox, []
        for rt, out, arrival_s, _ in outbox:
            try:
                rt.pub_output.publish(out.t0_ns, out.dt_ns, out.published)
                rt.latencies_s.append(time.perf_counter() - arrival_s)
                rt.processed_ns = out.t_end_ns
                rt.outputs += 1
                if self.on_output is not None:
                    self.on_output(rt.keys.base, out)
            except Exception as exc:  # as a failed step: the car stops, the others go on
                self._failed(rt, exc, "publishing")

    def drop(self, base: str) -> None:
        """Stop following car ``base`` (another worker took it): its subscription, twin
        and publishers go, on the worker thread, between two batches."""
        self._unsubscribe(f"{base}/**")

        def forget():
            rt = self.cars.pop(base, None)
            if rt is None:
                return
            for pub in (rt.pub_output, rt.pub_health):
                self._undeclare(pub)
            log.info("%s: no longer followed here", base)
        self._do(forget)

    def set_params(self, params, version: int | None = None) -> None:
        """Put another parameter set in force (``version``: its number on the server):
        every car's twin restarts from it (on the worker thread, between two batches, so
        no step sees a half-changed model)."""
        def swap():
            self.params = params
            self.params_identity = params_bus.identity(params, version)
            for rt in self.cars.values():
                rt.restarts += 1
                self._build(rt, "the new parameter set")
        self._do(swap)

    def restart(self, base: str) -> threading.Event:
        """Build the twin of car ``base`` (``multi/tower/car``) again on the set in force
        (on the worker thread); the event is set once that is done. KeyError: no such car."""
        rt = self.cars[base]
        done = threading.Event()

        def again():
            try:
                rt.restarts += 1
                self._build(rt, "restarted on request")
            finally:
                done.set()
        self._do(again)
        return done

    def status(self) -> dict[str, dict]:
        """Per car (key base): ``status`` (running | failed), ``reason`` and ``stale_s``
        (since its last batch arrived)."""
        now = time.perf_counter()
        return {base: {"status": rt.status, "reason": rt.reason,
                       "stale_s": now - rt.last_arrival_s}
                for base, rt in list(self.cars.items())}

    def has_car(self, base: str) -> bool:
        """Whether this twin has a runtime for car ``base`` (``multi/<tower>/<car>``)."""
        return base in self.cars

    def healths(self) -> dict[str, dict]:
        """Per car (key base) its twin's health (:meth:`health`)."""
        return {base: self.health(rt) for base, rt in list(self.cars.items())}

    def health(self, rt: CarRuntime) -> dict:
        lat = np.array(rt.latencies_s) if rt.latencies_s else np.zeros(1)
        twin = rt.twin
        al = twin.aligner if twin is not None else None
        return {
            "car": rt.keys.base, "worker": self.worker_id, "params": self.params_identity,
            "status": rt.status, "reason": rt.reason,
            "failures": rt.failures, "restarts": rt.restarts,
            "samples": twin.health.samples if twin is not None else 0, "outputs": rt.outputs,
            "latency_median_s": float(np.median(lat)),
            "latency_p99_s": float(np.quantile(lat, 0.99)),
            "lag_s": (rt.newest_sensor_ns - rt.processed_ns) * 1e-9,
            "stale_s": time.perf_counter() - rt.last_arrival_s,
            "bridged_samples": dict(al.bridged) if al is not None else {},
            "late_batches": al.late if al is not None else 0,
            "missing_batches": {k: g.missing_batches for k, g in list(rt.guards.items())},
            "drops": {k: v for k, v in self.drops.as_dict().items()
                      if k.startswith(rt.keys.base)},
            "resets": twin.health.resets if twin is not None else 0,
        }

    def publish_health(self) -> None:
        for rt in list(self.cars.values()):
            rt.pub_health.put(json.dumps(self.health(rt)).encode())

    def close(self, drain_s: float = 60.0) -> None:
        """Work off what the channels hold (up to ``drain_s``), then stop listening and
        stop: the summary of a run covers every message that arrived before."""
        self._stop_by = time.perf_counter() + drain_s
        self.stop_event.set()
        self.worker.join(timeout=drain_s + 2)
