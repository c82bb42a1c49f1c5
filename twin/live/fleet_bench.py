"""``twin bench fleet``: what the router, a twin worker and a recorder cost, and what 1000
cars need.

Three measurements, separate processes on loopback:

1. The router. A publisher puts 10 x 6 IMU batches (the live twin's block, 0.5 kB) on
   ``--keys`` keys as fast as blocking congestion control lets it, for ``--seconds``; a
   subscriber takes them all. Once through a ``twin router`` (both clients of it), and
   once peer to peer in the same run, as the baseline. The figures are the messages a
   second that arrive and the router's CPU time per message: the router's ceiling, with
   zenoh batching many messages into one write.
2. A worker, end to end. A ``twin router``, a load and one ``twin live --worker``, all
   clients of the router, and this process as the consumer of the outputs. The load is
   either a feeder (the default: ``--cars`` cars' sensors at 1 kHz, as a
   tower's bridge publishes them, with no plant behind them, so that the worker has a
   core of its own on a 2-core machine) or ``twin emulate --cars C --speed S`` (the
   plant, which costs as much CPU as the twin). The figures are the worker's CPU time
   per car and sensor second (bus in, decode, twin, encode, bus out), taken between two
   readings after the start-up, the sensor seconds counted from the outputs (cars per
   core is its inverse), and the router's CPU time per message it forwarded meanwhile:
   batches as the data path sends them, a hundred a second per stream, far fewer at a
   time than the ceiling's, and the cost a fleet pays.

3. A recorder of every key (``twin record``, as the server records), fed by the feeder
   through a router with no worker: a car's sensor messages and the twin's two output
   streams, as a fleet's recorder keeps them. Its CPU per car and sensor second and per
   message.
4. The server as a view: a ``twin serve`` whose own twin follows no car, fed the twin's
   two output streams of ``--cars`` cars by the feeder through a router (no worker, no
   browser): what keeping a car's buffers from the workers' outputs costs, per car and
   sensor second. Worker and view together give the cars per core end to end.

The second and third run once per sensor layout (``[bridge] layout``): the five streams a
block (today's tower path, the baseline), then one car frame a block, in the same run.
:func:`fleet_estimate` turns the three into workers, routers and recorders for a fleet.
The cost of a car to the router counts its sensor messages in and out to its worker, its
twin outputs in and out to one consumer, and the health; the workers learn of the cars
from liveliness tokens, which cost nothing per batch.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

from twin.procs import Child, free_port

# sensor messages a car sends a block: cabin and sledge IMU, two actuator states and the
# travel as five batches, or one car frame ([bridge] layout)
SENSOR_MESSAGES = {"streams": 5, "frames": 1}
LAYOUTS = tuple(SENSOR_MESSAGES)
OUTPUT_STREAMS = 2  # predicted and residual cabin IMU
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
hub, mode, seconds = sys.argv[1], sys.argv[2], float(sys.argv[3])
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
time.sleep(seconds)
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
from twin.bus.stream import BatchPublisher, announce_car
from twin.live.runner import STREAM_KIND, STREAM_OF_KEY
bus, cars, seconds, layout = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
what = sys.argv[5]  # "sensors", "outputs" (the twin's two, as a worker's) or "both"
ROWS = {"cabin": [0, 0, 9.81, 0, 0, 0], "sledge": [0, 0, 9.81, 0, 0, 0],
        "actuator1": [0] * 5, "actuator2": [0] * 5, "travel": [0] * 3}
ROWS["frame"] = sum(ROWS.values(), [])
DT_NS, N = 1_000_000, 10
s = open_session(load_bus_config(bus))
noise = 1e-3 * np.random.default_rng(1).standard_normal((64, N, len(ROWS["frame"])))
bases = [f"multi/bench/car{i}" for i in range(cars)]
paths = [(path, st) for path, st in STREAM_OF_KEY.items()
         if (st == "frame") == (layout == "frames") and what != "outputs"]
pubs = [[(BatchPublisher(s, f"{b}/{path}", STREAM_KIND[st]), np.array(ROWS[st], float))
         for path, st in paths] for b in bases]
healths = []  # with the outputs, a worker's health of each car once a second
if what != "sensors":
    healths = [(s.declare_publisher(b.replace("multi/", "twin/", 1) + "/health"),
                json.dumps({"car": b, "worker": "bench-feeder", "status": "running",
                            "reason": None, "stale_s": 0.0}).encode()) for b in bases]
    for b, car in zip(bases, pubs):
        twin = b.replace("multi/", "twin/", 1)
        car += [(BatchPublisher(s, f"{twin}/{out}/imu/cabin", wire.KIND_BY_NAME[kind]),
                 np.array(ROWS["cabin"], float))
                for out, kind in (("predicted", "imu"), ("residual", "residual"))]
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

def _client_bus(directory: Path, endpoint: str) -> Path:
    bus = directory / "bus.toml"
    bus.write_text('schema = "multi-twin.bus.v1"\n[session]\nmode = "client"\n'
                   f'hub = "{endpoint}"\nmulticast_scouting = false\n')
    return bus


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
        sub = Child("subscriber", ["-c", SUBSCRIBER, endpoint, mode, seconds + 8])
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
    """The consumer of every car's two outputs (as the fleet estimate has one): counts
    the residual samples, the sensor time the twins covered. It takes them from zenoh's
    channels every :data:`COUNT_PERIOD_S` (:mod:`twin.bus.polled`), not in a Python
    callback per message, which would cost the machine that the worker shares a wake-up
    per output."""

    COUNT_PERIOD_S = 0.02

    def __init__(self, session):
        from twin.bus import wire
        from twin.bus.polled import PolledSubscriptions
        self._peek = wire.peek
        self._lock = threading.Lock()
        self.samples = 0
        self.dt_ns = 0
        self._poller = PolledSubscriptions(
            session, [f"twin/*/*/{out}/imu/cabin" for out in ("predicted", "residual")],
            self._count, self.COUNT_PERIOD_S, 100_000, "bench-output-counter")

    def _count(self, taken: list[list]) -> None:
        for sample in taken[1]:  # the residuals; the predictions are only taken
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
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = em = worker = session = counter = None
    warmup_s = min(6.0, 1.5 * seconds)  # the cars' start-up; a short run needs less
    with tempfile.TemporaryDirectory() as tmp:
        bus = _client_bus(Path(tmp), endpoint)
        try:
            router = Child.twin("twin router", ["router", "--listen", endpoint])
            router.wait_line("twin router:", 30)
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
            _stop(em, worker, router)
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
    a key expression no car has) fed the two output streams of ``cars`` cars at 1 kHz by
    the feeder through a router: its CPU per car and sensor second, and the cars it
    shows (``/api/cars`` with samples buffered) at the end."""
    import secrets
    import urllib.request
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = feeder = server = None
    warmup_s = min(4.0, 1.5 * seconds)
    token, port = secrets.token_hex(8), free_port()
    with tempfile.TemporaryDirectory() as tmp:
        bus = _client_bus(Path(tmp), endpoint)
        try:
            router = Child.twin("twin router", ["router", "--listen", endpoint])
            router.wait_line("twin router:", 30)
            server = Child.twin("twin serve", [
                "serve", "--no-emulator", "--no-viser", "--cars", VIEW_ONLY_CARS, "--bus",
                bus, "--port", port, "--data-dir", Path(tmp) / "view-data", "--token", token])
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
            _stop(feeder, server, router)
    car_s = cars * (t1 - t0)
    return {"cars": cars, "window_s": round(t1 - t0, 2),
            "cars_shown": sum(c["samples_buffered"] > 0 for c in shown),
            "view_cpu_ms_per_car_s": round((c1 - c0) / car_s * 1e3, 2),
            "cars_per_core": round(car_s / (c1 - c0), 1)}


def recorder_cost(cars: int, seconds: float, layout: str = "streams") -> dict:
    """A ``twin record`` of every key (``multi/**`` and ``twin/**``, as the server records)
    through a router, fed by the feeder's ``cars`` cars at 1 kHz in ``layout`` with the
    twin's two output streams of each (the feeder publishes them, no worker): its CPU per
    car and sensor second and per message, the messages counted from the file."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = feeder = recorder = None
    warmup_s = min(4.0, 1.5 * seconds)
    with tempfile.TemporaryDirectory() as tmp:
        bus = _client_bus(Path(tmp), endpoint)
        out = Path(tmp) / "bench.mcap"
        try:
            router = Child.twin("twin router", ["router", "--listen", endpoint])
            router.wait_line("twin router:", 30)
            recorder = Child.twin("twin record", ["record", str(out), "--bus", bus, "--json"])
            recorder.wait_line("twin record: recording", 60)
            feeder = Child("feeder", ["-c", FEEDER, bus, cars, warmup_s + seconds + 3,
                                      layout, "both"])
            feeder.wait_line("feeding", 60)
            time.sleep(warmup_s)
            c0, t0 = recorder.cpu_s(), time.monotonic()
            time.sleep(seconds)
            c1, t1 = recorder.cpu_s(), time.monotonic()
            feeder.wait(60)
            recorder.interrupt_and_wait(60)
            summary = json.loads(recorder.stdout)
        finally:
            _stop(feeder, recorder, router)
    car_s = cars * (t1 - t0)
    msgs = car_s * (SENSOR_MESSAGES[layout] + OUTPUT_STREAMS) * BATCHES_PER_S
    dropped = sum(n for reasons in summary["dropped"].values() for n in reasons.values())
    return {"cars": cars, "layout": layout, "window_s": round(t1 - t0, 2),
            "messages_recorded": summary["total_messages"], "dropped": dropped,
            "recorder_cpu_ms_per_car_s": round((c1 - c0) / car_s * 1e3, 2),
            "recorder_cpu_us_per_msg": round((c1 - c0) / msgs * 1e6, 2),
            "cars_per_core": round(car_s / (c1 - c0), 1)}


def fleet_estimate(cars: int, cars_per_core: float, router_msgs_per_s: float,
                   router_cpu_us_per_msg: float,
                   recorder_cpu_us_per_msg: float | None = None,
                   layout: str = "streams",
                   view_cpu_ms_per_car_s: float | None = None) -> dict:
    """Worker cores and router cores for ``cars`` cars at 1 kHz from the measured costs.
    A car's traffic through the router: its sensor messages (``layout``) and output
    streams and its health, in and out once each (one consumer of the outputs). A router
    core forwards the smaller of its measured ceiling and one second of CPU at
    ``router_cpu_us_per_msg``.
    With ``recorder_cpu_us_per_msg``, also the cores of recorders that keep every car's
    sensor and output batches (their copy of the traffic is not in the routers'); with
    ``view_cpu_ms_per_car_s``, the cores of servers that show every car (the server as a
    view). The first bottleneck is the part that needs the most cores."""
    worker_cores = math.ceil(cars / cars_per_core)
    recorded = cars * (SENSOR_MESSAGES[layout] + OUTPUT_STREAMS) * BATCHES_PER_S
    recorder_cores = None if recorder_cpu_us_per_msg is None else \
        math.ceil(recorded * recorder_cpu_us_per_msg * 1e-6)
    view_cores = None if view_cpu_ms_per_car_s is None else \
        math.ceil(cars * view_cpu_ms_per_car_s * 1e-3)
    per_car = 2 * ((SENSOR_MESSAGES[layout] + OUTPUT_STREAMS) * BATCHES_PER_S + 1)  # in, out
    total = cars * per_car
    router_capacity = min(router_msgs_per_s, 1e6 / router_cpu_us_per_msg)
    routers = math.ceil(total / router_capacity)
    return {"cars": cars, "layout": layout, "worker_cores": worker_cores,
            "router_msgs_per_s": round(total),
            "router_capacity_msgs_per_s": round(router_capacity), "routers": routers,
            "cars_per_router": math.floor(router_capacity / per_car),
            "recorder_cores": recorder_cores, "view_cores": view_cores,
            "first_bottleneck": max(
                [(worker_cores, "the workers' CPU per car"),
                 (routers, "the router's forwarding"),
                 (recorder_cores or 0, "the recorders' CPU per message"),
                 (view_cores or 0, "the views' CPU per car")],
                key=lambda part: part[0])[1]}


def run(seconds: float, keys: int, cars: int, speed: float, fleet: int,
        load: str = "feeder", layouts: tuple[str, ...] = LAYOUTS,
        frame_cars: int | None = None) -> dict:
    """The router's ceiling and the server as a view, then per layout (today's five
    streams first, the baseline) a worker's and a recorder's cost, the cars per core of
    worker and view together, and the fleet they make. The worker follows ``cars`` cars
    of five streams and ``frame_cars`` (None: ``cars``) of frames: a worker's fixed costs
    (its polling, its zenoh threads) spread over the cars a core carries, and the five
    streams of 50 cars need more than one core; the view shows ``frame_cars`` cars, the
    recorders keep ``cars`` cars in both layouts."""
    peer = throughput(seconds, keys, through_router=False)
    routed = throughput(seconds, keys, through_router=True)
    view = view_cost(frame_cars or cars, seconds)
    per_layout = {}
    for layout in layouts:
        followed = frame_cars if layout == "frames" and frame_cars else cars
        worker = worker_cost(followed, seconds, speed, load, layout)
        recorder = recorder_cost(cars, seconds, layout)
        both_ms = worker["worker_cpu_ms_per_car_s"] + view["view_cpu_ms_per_car_s"]
        per_layout[layout] = {
            "worker": worker, "recorder": recorder,
            "worker_and_view": {"cpu_ms_per_car_s": round(both_ms, 2),
                                "cars_per_core": round(1e3 / both_ms, 1)},
            "fleet": fleet_estimate(fleet, worker["cars_per_core_end_to_end"],
                                    routed["msgs_per_s"], worker["router_cpu_us_per_msg"],
                                    recorder["recorder_cpu_us_per_msg"], layout,
                                    view["view_cpu_ms_per_car_s"])}
    return {"peer_to_peer": peer, "through_router": routed, "view": view,
            "layouts": per_layout,
            "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}}


def format_report(r: dict) -> str:
    p, q, v = r["peer_to_peer"], r["through_router"], r["view"]
    lines = [
        f"0.5 kB batches, one publisher to one subscriber ({r['machine']['cpus']} cpus):",
        f"  peer to peer     {p['msgs_per_s']:>9d} msgs/s",
        f"  through a router {q['msgs_per_s']:>9d} msgs/s, router "
        f"{q['router_cpu_us_per_msg']:.2f} us CPU per message",
        f"the server as a view of {v['cars']} cars' outputs ({v['cars_shown']} shown, "
        f"{v['window_s']:g} s): {v['view_cpu_ms_per_car_s']:.1f} ms CPU per car-second "
        f"({v['cars_per_core']:.0f} cars per core)"]
    for layout, m in r["layouts"].items():
        w, c, f = m["worker"], m["recorder"], m["fleet"]
        lines += [
            f"sensor layout {layout} ({SENSOR_MESSAGES[layout]} message(s) per car and "
            "block):",
            f"  one twin worker, {w['cars']} cars at {w['speed']:g}x real time through a "
            f"router ({w['cars_followed']} followed, {w['window_s']:g} s, the {w['load']} "
            f"kept {w['achieved_speed']:g}x):",
            f"    worker {w['worker_cpu_ms_per_car_s']:.1f} ms CPU per car-second -> "
            f"{w['cars_per_core_end_to_end']:.0f} cars per core end to end; router "
            f"{w['router_cpu_ms_per_car_s']:.1f} ms per car-second, "
            f"{w['router_cpu_us_per_msg']:.1f} us per message",
            f"    worker and view together {m['worker_and_view']['cpu_ms_per_car_s']:.1f} ms "
            f"per car-second -> {m['worker_and_view']['cars_per_core']:.0f} cars per core",
            f"  a recorder of every key, {c['cars']} fed cars (no worker), "
            f"{c['window_s']:g} s: {c['recorder_cpu_ms_per_car_s']:.1f} ms CPU per "
            f"car-second, {c['recorder_cpu_us_per_msg']:.1f} us per message "
            f"({c['cars_per_core']:.0f} cars per core), {c['messages_recorded']} messages "
            f"recorded, {c['dropped']} dropped",
            f"  a fleet of {f['cars']} cars at 1 kHz: {f['worker_cores']} worker cores, "
            f"{f['routers']} router cores for {f['router_msgs_per_s']} msgs/s (one forwards "
            f"{f['router_capacity_msgs_per_s']}, {f['cars_per_router']} cars), "
            f"{f['recorder_cores']} recorder cores to keep all of it"
            + (f", {f['view_cores']} view cores to show every car"
               if f["view_cores"] is not None else "")
            + f"; first bottleneck: {f['first_bottleneck']}"]
    return "\n".join(lines)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, default=10.0,
                   help="seconds of each measurement (default 10)")
    p.add_argument("--keys", type=int, default=50, help="keys of the router test (default 50)")
    p.add_argument("--cars", type=int, default=24,
                   help="cars of the worker test with five streams, and of the recorder "
                        "tests (default 24: the worker needs about 0.8 of a core)")
    p.add_argument("--frame-cars", type=int, default=48,
                   help="cars of the worker test with car frames (default 48: about the 50 "
                        "a core is aimed to carry)")
    p.add_argument("--load", choices=("feeder", "emulator"), default="feeder",
                   help="what feeds the worker: standstill readings with noise at 1 kHz, no "
                        "plant (default), or the emulator's plant at --speed")
    p.add_argument("--speed", type=float, default=0.5,
                   help="the emulator's speed, with --load emulator (default 0.5: two cores "
                        "carry 8 emulated cars and the worker)")
    p.add_argument("--fleet", type=int, default=1000, help="cars of the estimate (default 1000)")
    p.add_argument("--layout", choices=(*LAYOUTS, "both"), default="both",
                   help="how the cars' sensors come: five batches a block, one car frame a "
                        "block, or both, one after the other in the same run (default)")
    p.add_argument("--json", action="store_true", help="print JSON")


def report(args: argparse.Namespace) -> int:
    from twin.errors import InputError
    for name in ("seconds", "speed"):
        if getattr(args, name) <= 0:
            raise InputError(f"--{name} must be > 0")
    for name in ("keys", "cars", "frame_cars", "fleet"):
        if getattr(args, name) < 1:
            raise InputError(f"--{name.replace('_', '-')} must be at least 1")
    layouts = LAYOUTS if args.layout == "both" else (args.layout,)
    r = run(args.seconds, args.keys, args.cars, args.speed, args.fleet, args.load, layouts,
            args.frame_cars)
    print(json.dumps(r, indent=2) if args.json else format_report(r))
    return 0
