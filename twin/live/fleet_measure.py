"""The measurements of ``twin bench fleet`` (:mod:`twin.live.fleet_bench`), separate
processes on loopback:

1. The router. A publisher puts 10 x 6 IMU batches (the live twin's block, 0.5 kB) on
   ``--keys`` keys as fast as blocking congestion control lets it, for ``--seconds``; a
   subscriber takes them all. Once through a ``twin router`` (both clients of it), and
   once peer to peer in the same run, as the baseline. The figures are the messages a
   second that arrive and the router's CPU time per message: the router's ceiling, with
   zenoh batching many messages into one write.
2. A worker, end to end. A ``twin router``, a load and one ``twin live --worker``, all
   clients of the router, and this process as the consumer of the outputs. The load is
   either a feeder (the default: ``--cars`` cars' sensors at 1 kHz, as a tower's bridge
   publishes them, with no plant behind them, so that the worker has a core of its own
   on a 2-core machine) or ``twin emulate --cars C --speed S`` (the plant, which costs
   as much CPU as the twin). The figures are the worker's CPU time per car and sensor
   second (bus in, decode, twin, encode, bus out), taken between two readings after the
   start-up, the sensor seconds counted from the outputs (cars per core is its
   inverse), and the router's CPU time per message it forwarded meanwhile: batches as
   the data path sends them, a hundred a second per stream, far fewer at a time than
   the ceiling's, and the cost a fleet pays.
3. A recorder of every key (``twin record``, as the server records), fed by the feeder
   through a router with no worker: a car's sensor messages and the twin's output
   stream, as a fleet's recorder keeps them. Its CPU per car and sensor second and per
   message.
4. The server as a view: a ``twin serve`` whose own twin follows no car, fed the twin's
   output stream and a health of each car by the feeder through a router (no
   worker, no browser): what keeping a car's buffers from the workers' outputs costs,
   per car and sensor second.
5. The twin core of the worker's cars in this process (:func:`core_cost`), on a quiet
   machine and again while a router, the feeder and a worker's bus side without its
   twin carry the same traffic: what the twin costs under the load the worker sees, and
   what the bus side costs alone. On a 2-core machine the core's CPU per block rises
   under that load (by 15 to 60 % in the runs of 2026-12-25); the worker's end-to-end
   figure is to be read against it.
"""

from __future__ import annotations

import contextlib
import json
import statistics
import tempfile
import threading
import time
from pathlib import Path

from twin.procs import Child, free_port

# sensor messages a car sends a block: cabin and sledge IMU, two actuator states and the
# travel as five batches, or one car frame ([bridge] layout)
SENSOR_MESSAGES = {"streams": 5, "frames": 1}
LAYOUTS = tuple(SENSOR_MESSAGES)
OUTPUT_STREAMS = 1  # the twin output: predicted and residual cabin IMU in one batch
VIEW_ONLY_CARS = "multi/no-tower/*"  # the view server's own twin follows none of the cars
BATCHES_PER_S = 100  # 1 kHz in batches of 10 samples


def msgs_per_car_s_measured(layout: str) -> int:
    """One car's traffic through the router in the worker measurement: sensors in and out
    to the worker, outputs in and out to the bench's counter, health in (nobody
    subscribes to it there)."""
    return 2 * (SENSOR_MESSAGES[layout] + OUTPUT_STREAMS) * BATCHES_PER_S + 1

PUBLISHER = r"""
import json, sys, time
import numpy as np, zenoh
from dataclasses import replace
from twin.bus import wire
from twin.bus.session import load_bus_config, open_session
hub, mode, keys, seconds = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4])
cfg = replace(load_bus_config(), mode=mode, hub=hub)
s = open_session(cfg, is_hub=mode == "peer")
imu = wire.KIND_BY_NAME["imu"]
payload = wire.encode(wire.Batch(imu, 0, 0, 1_000_000, np.zeros((10, 6)), 0))
pubs = [s.declare_publisher(f"bench/fleet/{k}", express=False,
                            congestion_control=zenoh.CongestionControl.BLOCK)
        for k in range(keys)]
deadline = time.monotonic() + 30
while not all(p.matching_status.matching for p in pubs) and time.monotonic() < deadline:
    time.sleep(0.01)
time.sleep(0.3)
sent, end = 0, time.monotonic() + seconds
while time.monotonic() < end:
    for p in pubs:
        p.put(payload)
    sent += keys
time.sleep(0.5)
print(json.dumps({"sent": sent}))
s.close()
"""

SUBSCRIBER = r"""
import json, sys, threading, time
from dataclasses import replace
from twin.bus.session import load_bus_config, open_session
hub, mode, cap_s = sys.argv[1], sys.argv[2], float(sys.argv[3])
QUIET_S = 1.0  # the publisher is done once nothing came for this long after the first
cfg = replace(load_bus_config(), mode=mode, hub=hub)
s = open_session(cfg, is_hub=False)
lock = threading.Lock()
got = {"n": 0, "first": None, "last": None}
def on(sample):
    now = time.monotonic()
    with lock:
        got["n"] += 1
        got["first"] = got["first"] or now
        got["last"] = now
sub = s.declare_subscriber("bench/fleet/*", on)
print("subscribed", file=sys.stderr, flush=True)
end = time.monotonic() + cap_s
while time.monotonic() < end:
    time.sleep(0.1)
    with lock:
        if got["last"] is not None and time.monotonic() - got["last"] > QUIET_S:
            break
with lock:
    span = (got["last"] - got["first"]) if got["n"] > 1 else float("nan")
    print(json.dumps({"received": got["n"], "span_s": span}))
s.close()
"""


# The load of the worker measurement: ``cars`` cars' five sensor streams at 1 kHz in
# batches of 10, as a tower's bridge publishes them (layout "streams"), or one car frame
# a block (layout "frames"), a BatchPublisher per key and a liveliness token per car, but
# with no plant behind them: the emulator's plant costs as much CPU
# as the twin, and on a 2-core machine it would leave the worker no core of its own.
# Standstill readings with noise: the twin's cost hardly depends on the values (a
# fixed number of operations a sample).
FEEDER = r"""
import json, sys, time
import numpy as np
from twin.bus import wire
from twin.bus.session import load_bus_config, open_session
from twin.bus.keys import OUTPUT_PATH
from twin.bus.stream import BatchPublisher, announce_car
from twin.live.runner import STREAM_OF_KEY
bus, cars, seconds, layout = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
what = sys.argv[5]  # "sensors", "outputs" (the twin's, as a worker's) or "both"
ROWS = {"cabin": [0, 0, 9.81, 0, 0, 0], "sledge": [0, 0, 9.81, 0, 0, 0],
        "actuator1": [0] * 5, "actuator2": [0] * 5, "travel": [0] * 3}
ROWS["frame"] = sum(ROWS.values(), [])
DT_NS, N = 1_000_000, 10
s = open_session(load_bus_config(bus))
noise = 1e-3 * np.random.default_rng(1).standard_normal((64, N, len(ROWS["frame"])))
bases = [f"multi/bench/car{i}" for i in range(cars)]
paths = [(path, st) for path, st in STREAM_OF_KEY.items()
         if (st == "frame") == (layout == "frames") and what != "outputs"]
pubs = [[(BatchPublisher(s, f"{b}/{path}", wire.STREAM_KIND[st]), np.array(ROWS[st], float))
         for path, st in paths] for b in bases]
healths = []  # with the outputs, a worker's health of each car once a second
if what != "sensors":
    healths = [(s.declare_publisher(b.replace("multi/", "twin/", 1) + "/health"),
                json.dumps({"car": b, "worker": "bench-feeder", "status": "running",
                            "reason": None, "stale_s": 0.0}).encode()) for b in bases]
    for b, car in zip(bases, pubs):
        twin = b.replace("multi/", "twin/", 1)
        car.append((BatchPublisher(s, f"{twin}/{OUTPUT_PATH}", wire.TWIN_OUTPUT),
                    np.array(ROWS["cabin"] * 2, float)))
tokens = [announce_car(s, b) for b in bases]  # held: how the worker learns of the cars
print("feeding", file=sys.stderr, flush=True)
start = time.monotonic()
for k in range(int(seconds * 1e9 / (N * DT_NS))):
    wait = start + k * N * DT_NS * 1e-9 - time.monotonic()  # late: sent at once
    if wait > 0:
        time.sleep(wait)
    for car in pubs:
        for j, (pub, row) in enumerate(car):
            pub.publish(k * N * DT_NS, DT_NS, row + noise[(k + j) % 64, :, :len(row)])
    if k % 100 == 0:
        for pub, doc in healths:
            pub.put(doc)
time.sleep(1.0)
s.close()
"""

# A worker's bus side without its twin: the cars' sensor keys through ring channels,
# polled as the live twin polls them, each sample's payload taken, nothing stepped
DRAINER = r"""
import json, sys, time, zenoh
from twin.bus.session import load_bus_config, open_session
from twin.live.runner import POLL_BUSY_S
bus, cars, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
s = open_session(load_bus_config(bus))
subs = [s.declare_subscriber(f"multi/bench/car{i}/**", zenoh.handlers.RingChannel(1000))
        for i in range(cars)]
print("draining", file=sys.stderr, flush=True)
end, taken = time.monotonic() + seconds, 0
try:
    while time.monotonic() < end:
        took = 0
        for sub in subs:
            while (sample := sub.try_recv()) is not None:
                sample.payload.to_bytes()
                took += 1
        taken += took
        if not took:
            time.sleep(POLL_BUSY_S)
except KeyboardInterrupt:
    pass
print(json.dumps({"taken": taken}))
s.close()
"""


def _client_bus(directory: Path, endpoint: str) -> Path:
    bus = directory / "bus.toml"
    bus.write_text('schema = "multi-twin.bus.v1"\n[session]\nmode = "client"\n'
                   f'hub = "{endpoint}"\nmulticast_scouting = false\n')
    return bus


@contextlib.contextmanager
def _routed():
    """A ``twin router`` on a free loopback port and a client bus file for it, in a
    temporary folder: (bus file, router, folder); the router stops on leaving."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with tempfile.TemporaryDirectory() as tmp:
        bus = _client_bus(Path(tmp), endpoint)
        router = Child.twin("twin router", ["router", "--listen", endpoint])
        try:
            router.wait_line("twin router:", 30)
            yield bus, router, Path(tmp)
        finally:
            router.stop()


def _stop(*children: Child | None) -> None:
    for child in children:
        if child is not None:
            child.stop()


def throughput(seconds: float, keys: int, through_router: bool) -> dict:
    """Messages a second from one publisher to one subscriber, through a router or peer
    to peer; with a router, its CPU time per message."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = sub = pub = None
    try:
        if through_router:
            router = Child.twin("twin router", ["router", "--listen", endpoint])
            router.wait_line("twin router:", 30)
        mode = "client" if through_router else "peer"
        pub = Child("publisher", ["-c", PUBLISHER, endpoint, mode, keys, seconds])
        if not through_router:
            time.sleep(1.0)  # the publisher is the hub: it listens first
        sub = Child("subscriber", ["-c", SUBSCRIBER, endpoint, mode, seconds + 40])
        sub.wait_line("subscribed", 30)
        cpu0 = router.cpu_s() if router else 0.0
        pub.wait(seconds + 60)
        cpu1 = router.cpu_s() if router else 0.0
        sub.wait(30)
        sent = json.loads(pub.stdout)["sent"]
        got = json.loads(sub.stdout)
    finally:
        _stop(pub, sub, router)
    rate = got["received"] / got["span_s"] if got["span_s"] > 0 else float("nan")
    out = {"sent": sent, "received": got["received"], "msgs_per_s": round(rate)}
    if through_router:
        out["router_cpu_us_per_msg"] = round((cpu1 - cpu0) / max(got["received"], 1) * 1e6, 2)
    return out


class OutputCounter:
    """The consumer of every car's output (as the fleet estimate has one): counts its
    samples, the sensor time the twins covered. It takes them from zenoh's
    channels every :data:`COUNT_PERIOD_S` (:mod:`twin.bus.polled`), not in a Python
    callback per message, which would cost the machine that the worker shares a wake-up
    per output."""

    COUNT_PERIOD_S = 0.02

    def __init__(self, session):
        from twin.bus import wire
        from twin.bus.keys import OUTPUT_PATH
        from twin.bus.polled import PolledSubscriptions
        self._peek = wire.peek
        self._lock = threading.Lock()
        self.samples = 0
        self.dt_ns = 0
        self._poller = PolledSubscriptions(
            session, [f"twin/*/*/{OUTPUT_PATH}"],
            self._count, self.COUNT_PERIOD_S, 100_000, "bench-output-counter")

    def _count(self, taken: list[list]) -> None:
        for sample in taken[0]:
            head = self._peek(sample.payload.to_bytes())
            if head is not None:
                with self._lock:
                    self.samples += head.n
                    self.dt_ns = head.dt_ns

    def sensor_s(self) -> float:
        with self._lock:
            return self.samples * self.dt_ns * 1e-9

    def close(self) -> None:
        self._poller.close()


def worker_cost(cars: int, seconds: float, speed: float, load: str = "feeder",
                layout: str = "streams") -> dict:
    """One ``twin live --worker`` following ``cars`` cars through a router, fed by
    ``load`` (``feeder`` at 1 kHz, or ``emulator`` at ``speed``) in ``layout``
    (:data:`LAYOUTS`): its CPU per car and sensor second, and the router's. The sensor
    seconds are those the twins' outputs covered in the window (a load that falls behind
    on a busy machine makes fewer than ``cars`` times its speed per second)."""
    from twin.bus.session import load_bus_config, open_session
    em = worker = session = counter = None
    warmup_s = min(6.0, 1.5 * seconds)  # the cars' start-up; a short run needs less
    with _routed() as (bus, router, _):
        try:
            session = open_session(load_bus_config(bus))
            counter = OutputCounter(session)
            worker = Child.twin("twin live --worker", ["live", "--worker", "--worker-id",
                                                       "bench", "--bus", bus, "--json"])
            worker.wait_line("worker bench following", 60)
            if load == "emulator":
                em = Child.twin("twin emulate", ["emulate", "--cars", cars, "--bus", bus,
                                                 "--join", "--speed", speed, "--step-batches",
                                                 2, "--layout", layout, "--duration",
                                                 warmup_s + seconds + 5])
            else:
                em = Child("feeder", ["-c", FEEDER, bus, cars, warmup_s + seconds + 5,
                                      layout, "sensors"])
                em.wait_line("feeding", 60)
            time.sleep(warmup_s)
            w0, r0, t0, s0 = worker.cpu_s(), router.cpu_s(), time.monotonic(), \
                counter.sensor_s()
            time.sleep(seconds)
            w1, r1, t1, s1 = worker.cpu_s(), router.cpu_s(), time.monotonic(), \
                counter.sensor_s()
            worker.interrupt_and_wait(60)
            summary = json.loads(worker.stdout)
        finally:
            _stop(em, worker)
            if counter is not None:
                counter.close()
            if session is not None:
                session.close()
    car_s = s1 - s0  # sensor seconds of all cars the twins covered in the window
    if car_s <= 0:
        raise RuntimeError("the worker produced no outputs in the measurement window")
    followed = sum(h["outputs"] > 0 for h in summary["cars"].values())
    return {"cars": cars, "cars_followed": followed, "load": load, "layout": layout,
            "speed": speed if load == "emulator" else 1.0,
            "window_s": round(t1 - t0, 2),
            "achieved_speed": round(car_s / (cars * (t1 - t0)), 3),
            "worker_cpu_ms_per_car_s": round((w1 - w0) / car_s * 1e3, 2),
            "cars_per_core_end_to_end": round(car_s / (w1 - w0), 1),
            "router_cpu_ms_per_car_s": round((r1 - r0) / car_s * 1e3, 2),
            "router_cpu_us_per_msg": round((r1 - r0) / (car_s * msgs_per_car_s_measured(
                layout)) * 1e6, 2)}


def view_cost(cars: int, seconds: float) -> dict:
    """A ``twin serve`` as a view only (no emulator, no 3D view, its own twin following
    a key expression no car has) fed the output stream of ``cars`` cars at 1 kHz by
    the feeder through a router: its CPU per car and sensor second, and the cars it
    shows (``/api/cars`` with samples buffered) at the end."""
    import secrets
    import urllib.request
    feeder = server = None
    warmup_s = min(4.0, 1.5 * seconds)
    token, port = secrets.token_hex(8), free_port()
    with _routed() as (bus, _, tmp):
        try:
            server = Child.twin("twin serve", [
                "serve", "--no-emulator", "--no-viser", "--cars", VIEW_ONLY_CARS, "--bus",
                bus, "--port", port, "--data-dir", tmp / "view-data", "--token", token])
            server.wait_line("dashboard:", 120)
            feeder = Child("feeder", ["-c", FEEDER, bus, cars, warmup_s + seconds + 3,
                                      "frames", "outputs"])
            feeder.wait_line("feeding", 60)
            time.sleep(warmup_s)
            c0, t0 = server.cpu_s(), time.monotonic()
            time.sleep(seconds)
            c1, t1 = server.cpu_s(), time.monotonic()
            req = urllib.request.Request(f"http://127.0.0.1:{port}/api/cars",
                                         headers={"Authorization": f"Bearer {token}"})
            with urllib.request.urlopen(req, timeout=30) as resp:
                shown = json.loads(resp.read())
        finally:
            _stop(feeder, server)
    car_s = cars * (t1 - t0)
    return {"cars": cars, "window_s": round(t1 - t0, 2),
            "cars_shown": sum(c["samples_buffered"] > 0 for c in shown),
            "view_cpu_ms_per_car_s": round((c1 - c0) / car_s * 1e3, 2),
            "cars_per_core": round(car_s / (c1 - c0), 1)}


def recorder_cost(cars: int, seconds: float, layout: str = "streams") -> dict:
    """A ``twin record`` of every key (``multi/**`` and ``twin/**``, as the server records)
    through a router, fed by the feeder's ``cars`` cars at 1 kHz in ``layout`` with the
    twin's output stream of each (the feeder publishes them, no worker): its CPU per
    car and sensor second and per message, the messages counted from the file."""
    feeder = recorder = None
    warmup_s = min(4.0, 1.5 * seconds)
    with _routed() as (bus, _, tmp):
        out = tmp / "bench.mcap"
        try:
            recorder = Child.twin("twin record", ["record", str(out), "--bus", bus, "--json"])
            recorder.wait_line("twin record: recording", 60)
            feeder = Child("feeder", ["-c", FEEDER, bus, cars, warmup_s + seconds + 3,
                                      layout, "both"])
            feeder.wait_line("feeding", 60)
            time.sleep(warmup_s)
            c0, t0 = recorder.cpu_s(), time.monotonic()
            time.sleep(seconds)
            c1, t1 = recorder.cpu_s(), time.monotonic()
            feeder.stop()  # the window is over: the recorder writes what it has taken
            recorder.interrupt_and_wait(60)
            summary = json.loads(recorder.stdout)
        finally:
            _stop(feeder, recorder)
    car_s = cars * (t1 - t0)
    msgs = car_s * (SENSOR_MESSAGES[layout] + OUTPUT_STREAMS) * BATCHES_PER_S
    dropped = sum(n for reasons in summary["dropped"].values() for n in reasons.values())
    return {"cars": cars, "layout": layout, "window_s": round(t1 - t0, 2),
            "messages_recorded": summary["total_messages"], "dropped": dropped,
            "recorder_cpu_ms_per_car_s": round((c1 - c0) / car_s * 1e3, 2),
            "recorder_cpu_us_per_msg": round((c1 - c0) / msgs * 1e6, 2),
            "cars_per_core": round(car_s / (c1 - c0), 1)}


WARM_BLOCKS = 5  # a twin's first blocks, not timed in core_cost


def core_cost(cars: int, seconds: float, layout: str = "frames") -> dict:
    """The twin core of ``cars`` cars in this process, one thread, stepped as ``twin live``
    steps them (:func:`twin.live.bench.step_with_wire`) on emulator blocks in ``layout``:
    first on a quiet machine, then while a router, the feeder and a worker's bus side
    without its twin (:data:`DRAINER`) carry the cars' sensor traffic on the machine. The
    figures are this thread's CPU per block and cars per core both times, and the bus
    side's CPU per car-second: on two cores the other processes share the caches and
    the host's time with the twin, which a figure on a quiet machine does not hold."""
    from twin import params as params_mod
    from twin.bus import wire
    from twin.live.bench import step_with_wire
    from twin.live.car import CarTwin
    from twin.tower.emulator import Emulator, block_batches
    from twin.tower.scenario import load_scenario
    params = params_mod.load()
    em = Emulator(load_scenario(), params=params)
    blocks = [em.step_block() for _ in range(WARM_BLOCKS + max(50, int(seconds * 20)))]
    rows = [[(name, wire.encode(b)) for name, b in block_batches(blk, layout, seq).items()]
            for seq, blk in enumerate(blocks)]
    dt_ns = blocks[0].dt_ns

    def cpu_us_per_block() -> float:
        """The median of three passes, each over fresh twins after their first blocks
        (a twin builds its integrator on its first block)."""
        costs = []
        for _ in range(3):
            twins = [CarTwin(params, dt_ns) for _ in range(cars)]
            step_with_wire(twins, rows[:WARM_BLOCKS])
            c = time.thread_time()
            step_with_wire(twins, rows[WARM_BLOCKS:])
            costs.append((time.thread_time() - c) / (cars * (len(rows) - WARM_BLOCKS)) * 1e6)
        return statistics.median(costs)

    quiet = cpu_us_per_block()
    feeder = drainer = None
    with _routed() as (bus, _, _tmp):
        try:
            drainer = Child("drainer", ["-c", DRAINER, bus, cars, 8 * seconds + 60])
            drainer.wait_line("draining", 60)
            feeder = Child("feeder", ["-c", FEEDER, bus, cars, 8 * seconds + 60, layout,
                                      "sensors"])
            feeder.wait_line("feeding", 60)
            time.sleep(min(3.0, seconds))
            d0, t0 = drainer.cpu_s(), time.monotonic()
            loaded = cpu_us_per_block()
            d1, t1 = drainer.cpu_s(), time.monotonic()
            feeder.stop()
            drainer.interrupt_and_wait(30)
            taken = json.loads(drainer.stdout)["taken"]
        finally:
            _stop(feeder, drainer)
    block_s = blocks[0].dt_ns * len(blocks[0].cabin) * 1e-9
    return {"cars": cars, "layout": layout, "blocks": len(rows) - WARM_BLOCKS,
            "quiet_cpu_us_per_block": round(quiet, 1),
            "quiet_cars_per_core": round(block_s * 1e6 / quiet, 1),
            "loaded_cpu_us_per_block": round(loaded, 1),
            "loaded_cars_per_core": round(block_s * 1e6 / loaded, 1),
            "bus_side_cpu_ms_per_car_s": round((d1 - d0) / (cars * (t1 - t0)) * 1e3, 2),
            "bus_side_batches_taken": taken}
