"""``twin bench live``: the data path's latency and the twin's capacity, side by side.

Three figures from one run, on this machine:

1. **Raw zenoh one-way latency** on an idle machine: a publisher process (the hub) sends
   small messages (32 bytes) at 1 kHz with its CLOCK_MONOTONIC time in the payload; a
   subscriber process (another peer on loopback) takes the difference on arrival.
2. **The twin's sample-to-residual latency**: the emulator (the hub, real time) -> the
   twin's process (a :class:`~twin.live.runner.LiveTwin`, as ``twin live`` runs it) ->
   an observer process. For each residual batch the observer takes its arrival time
   minus the publish time of the last sensor message that batch needed (the block
   holding its last sample plus the look-ahead, the latest of the five streams). So it
   holds two bus hops, the queue, alignment, sledge-motion estimate, model step and
   encoding; not the up to 10 ms a sample waits in its batch of 10 at the tower (that is
   the bridge's batching).

   **The raw two hops in the same run**: a relay process, a bare zenoh subscriber that
   puts every sensor batch again untouched on ``bench/echo/...``, stands beside the
   twin's process; the observer takes, per block, the arrival of the last of its five
   echoes minus the same publish time. The twin's addition to the p99 is the difference
   of the two p99s. On two cores the emulator's plant, the twin, the relay and the
   observer compete for the CPU, and a thread woken on a busy machine waits for one
   (with the twin pinned to a core of its own, its queue's p99 fell from 1.5 to 0.4 ms):
   that share is the machine's load, which the idle figure of (1) does not hold and the
   relay does. The relay is a process of its own, not a subscriber in the twin's, so
   that it waits for no lock the twin holds. Also the twin's own figure (a batch's take
   from its zenoh channel to the residual's publication; the wait in the channel, up to
   one poll pause, is not in it). Each without the first half second (start-up).
3. **Cars per core at 1 kHz**: in-process, one thread, the time CarTwin takes for N s
   of one car's sensor data (made beforehand by the emulator's plant, offline; not
   timed). "twin core" holds alignment, sledge motion, the 3-DOF model step (exponential
   integrator, compiled) and the residual; "with wire" adds decoding and checking every
   input batch (StreamGuard) and encoding both output batches, as ``twin live`` does;
   "one car frame a block" the same with the block's five streams sent as one car frame
   (``[bridge] layout = "frames"``). Cars per core = sensor seconds / wall seconds. Not
   included: zenoh's own threads and the receiving of the messages, which ``twin bench
   fleet`` measures end to end.

Aim (issue 16): the twin adds under 1 ms to the p99, and at least 50 cars per core.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import numpy as np

from twin.procs import Child, free_port

RAW_PUB = r"""
import struct, sys, time
from twin.bus.session import load_bus_config, open_session
import zenoh
hub, n = sys.argv[1], int(sys.argv[2])
s = open_session(load_bus_config().with_hub(hub), is_hub=True)
pub = s.declare_publisher("bench/raw", congestion_control=zenoh.CongestionControl.BLOCK,
                          express=True)
deadline = time.monotonic() + 30
while not pub.matching_status.matching and time.monotonic() < deadline:
    time.sleep(0.01)
time.sleep(0.3)
t0 = time.perf_counter()
for k in range(n):
    time.sleep(max(0.0, t0 + k * 1e-3 - time.perf_counter()))
    pub.put(struct.pack("<qq", time.clock_gettime_ns(time.CLOCK_MONOTONIC), k) + bytes(16))
time.sleep(0.3)
s.close()
"""

RAW_SUB = r"""
import json, struct, sys, threading, time
from twin.bus.session import load_bus_config, open_session
hub, n = sys.argv[1], int(sys.argv[2])
lat, done = [], threading.Event()
def on(sample):
    now = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
    sent, k = struct.unpack_from("<qq", sample.payload.to_bytes())
    lat.append(now - sent)
    if len(lat) >= n:
        done.set()
s = open_session(load_bus_config().with_hub(hub), is_hub=False)
sub = s.declare_subscriber("bench/raw", on)
done.wait(60)
print(json.dumps({"received": len(lat), "lat_ns": lat}))
s.close()
"""

TWIN = r"""
import json, sys, time, warnings
from twin import params as params_mod
from twin.bus.session import load_bus_config, open_session
from twin.live.bench import run_until_quiet
from twin.live.runner import LiveTwin
hub, car, cap_s, warm = sys.argv[1], sys.argv[2], float(sys.argv[3]), int(sys.argv[4])
params = params_mod.load()
s = open_session(load_bus_config().with_hub(hub), is_hub=False)
twin = LiveTwin(s, car, params)  # what twin live runs
def newest():
    rt = twin.cars.get(car)
    return rt.last_arrival_s if rt is not None and rt.last_arrival_s > 0 else None
run_until_quiet(newest, cap_s)
twin.close()
rt = twin.cars[car]
print(json.dumps({"health": twin.health(rt),
                  "in_process_ns": [int(x * 1e9) for x in list(rt.latencies_s)[warm:]]}))
s.close()
"""

RELAY = r"""
import sys, time
import zenoh
from twin.bus.session import load_bus_config, open_session
from twin.bus.stream import EXPRESS
from twin.live.bench import run_until_quiet
hub, car, cap_s = sys.argv[1], sys.argv[2], float(sys.argv[3])
s = open_session(load_bus_config().with_hub(hub), is_hub=False)
pubs = {}
newest = [None]
def relay(sample):  # each sensor batch put again as it came: zenoh's two hops, no twin
    newest[0] = time.perf_counter()
    key = str(sample.key_expr)
    pub = pubs.get(key)
    if pub is None:
        pub = pubs[key] = s.declare_publisher(
            "bench/echo/" + key, congestion_control=zenoh.CongestionControl.BLOCK,
            express=EXPRESS)
    pub.put(sample.payload)
sub = s.declare_subscriber(car + "/**", relay)
run_until_quiet(lambda: newest[0], cap_s)
s.close()
"""

OBSERVER = r"""
import bisect, json, sys, threading, time
from twin.bus import wire
from twin.bus.keys import OUTPUT_PATH
from twin.bus.session import load_bus_config, open_session
from twin.live.bench import run_until_quiet
hub, car, twin_car, cap_s, warm = (sys.argv[1], sys.argv[2], sys.argv[3],
                                   float(sys.argv[4]), int(sys.argv[5]))
newest = [None]
lock = threading.Lock()
pub_of_block = {}   # sensor t0 -> [streams received, their latest publish time (ns)]
echo_of_block = {}  # sensor t0 -> [echoes received, the latest one's arrival (ns)]
resid = []  # (arrival, the newest sample it needed) per residual batch
def latest(blocks, t0, t_ns):
    seen = blocks.setdefault(t0, [0, 0])
    seen[0] += 1
    seen[1] = max(seen[1], t_ns)
def on_sensor(sample):
    newest[0] = time.perf_counter()
    head = wire.peek(sample.payload.to_bytes())
    with lock:
        latest(pub_of_block, head.t0_ns, head.publish_ns)
def on_echo(sample):
    now = time.time_ns()
    head = wire.peek(sample.payload.to_bytes())
    with lock:
        latest(echo_of_block, head.t0_ns, now)
def on_resid(sample):
    now = time.time_ns()
    head = wire.peek(sample.payload.to_bytes())
    last = head.t0_ns + head.dt_ns * (head.n - 1)
    with lock:
        resid.append((now, last + 2 * head.dt_ns))  # the sledge differentiator's look-ahead
s = open_session(load_bus_config().with_hub(hub), is_hub=False)
subs = [s.declare_subscriber(car + "/**", on_sensor),
        s.declare_subscriber("bench/echo/" + car + "/**", on_echo),
        s.declare_subscriber(f"{twin_car}/{OUTPUT_PATH}", on_resid)]
run_until_quiet(lambda: newest[0], cap_s)
with lock:
    # matched once every batch is in: a residual may overtake the observer's own copy
    # of the sensor batches it needed, which online would pin it on the block before
    complete = {t0: pub for t0, (n, pub) in pub_of_block.items() if n == 5}
    t0s = sorted(pub_of_block)
    lat = []
    for arrival, need in resid:
        k = bisect.bisect_right(t0s, need) - 1  # the block whose samples it needed
        if k >= 0 and t0s[k] in complete:
            lat.append(arrival - complete[t0s[k]])
    # a block through the relay untouched: its five streams' echoes all in
    echo = [arrival - complete[t0] for t0, (n, arrival) in sorted(echo_of_block.items())
            if n == 5 and t0 in complete]
    print(json.dumps({"lat_ns": lat[warm:], "echo_ns": echo[warm:]}))
s.close()
"""

WARM_BLOCKS = 50  # the first half second of either path: start-up, not the steady state
START_WAIT_S = 30.0  # how long the emulator waits for the twin, relay and observer
QUIET_S = 1.0  # a process of the latency run ends this long after the last sensor batch


def run_until_quiet(newest, cap_s: float, quiet_s: float = QUIET_S) -> None:
    """Return once the data have come and then stopped for ``quiet_s`` (``newest()``: the
    newest arrival on ``time.perf_counter``, None before the first), or after ``cap_s``.
    The processes of :func:`twin_latency` end on the data, not on a clock of their own,
    so one that starts late (imports on a loaded machine) still sees the whole run."""
    end = time.perf_counter() + cap_s
    while time.perf_counter() < end:
        t = newest()
        if t is not None and time.perf_counter() - t > quiet_s:
            return
        time.sleep(0.05)


def _stats_ms(lat_ns) -> dict:
    a = np.asarray(lat_ns, dtype=float) * 1e-6
    if a.size == 0:
        return {"n": 0, "median_ms": float("nan"), "p99_ms": float("nan")}
    return {"n": int(a.size), "median_ms": round(float(np.median(a)), 3),
            "p99_ms": round(float(np.quantile(a, 0.99)), 3)}


def raw_zenoh_latency(seconds: float) -> dict:
    """One-way latency of 32-byte messages at 1 kHz between two peer processes."""
    hub, n = f"tcp/127.0.0.1:{free_port()}", int(seconds * 1000)
    pub = Child("publisher", ["-c", RAW_PUB, hub, n])
    time.sleep(0.5)
    sub = Child("subscriber", ["-c", RAW_SUB, hub, n])
    try:
        sub.wait(timeout_s=seconds + 60)
        pub.wait(timeout_s=30)
    finally:
        for c in (pub, sub):
            c.stop()
    d = json.loads(sub.stdout)
    return {**_stats_ms(d["lat_ns"][100:]), "sent": n, "received": d["received"]}


def twin_latency(seconds: float) -> dict:
    """Emulator (real time) -> the twin's process -> observer: sample-to-residual latency,
    and beside it in the same run the raw two hops emulator -> relay -> observer (each
    sensor batch put again untouched), so that the difference of the two is what the
    twin adds and not what the machine's load adds to zenoh."""
    hub = f"tcp/127.0.0.1:{free_port()}"
    car, twin_car = "multi/rottweil/car1", "twin/rottweil/car1"
    em = Child.twin("twin emulate", ["emulate", "--hub", hub, "--duration",
                                     str(seconds + 1.0), "--wait", str(START_WAIT_S),
                                     "--peers", "3", "--json"])
    procs = [em]
    try:
        em.wait_line("twin emulate:", 30.0)
        cap_s = seconds + START_WAIT_S + 10.0
        live = Child("twin live", ["-c", TWIN, hub, car, cap_s, WARM_BLOCKS])
        relay = Child("relay", ["-c", RELAY, hub, car, cap_s])
        obs = Child("observer", ["-c", OBSERVER, hub, car, twin_car, cap_s, WARM_BLOCKS])
        procs += [live, relay, obs]
        em.wait_line("subscribers ready", 30.0)
        em.wait(timeout_s=seconds + 60)
        for c in (obs, live, relay):
            c.wait(timeout_s=60)
    finally:
        for c in procs:
            c.stop()
    seen, twin = json.loads(obs.stdout), json.loads(live.stdout)
    health, path, raw = twin["health"], _stats_ms(seen["lat_ns"]), _stats_ms(seen["echo_ns"])
    in_process = _stats_ms(twin["in_process_ns"])
    return {**path,
            "raw_two_hops_median_ms": raw["median_ms"], "raw_two_hops_p99_ms": raw["p99_ms"],
            "raw_two_hops_n": raw["n"],
            "twin_addition_p99_ms": round(path["p99_ms"] - raw["p99_ms"], 3),
            "twin_in_process_median_ms": in_process["median_ms"],
            "twin_in_process_p99_ms": in_process["p99_ms"],
            "lag_ms": round(health["lag_s"] * 1e3, 3),
            "bridged_samples": sum(health["bridged_samples"].values())}


def cars_per_core(sim_seconds: float, params=None) -> dict:
    """Wall time of one car's twin over ``sim_seconds`` of 1 kHz data, in-process."""
    from twin import params as params_mod
    from twin.bus import wire
    from twin.live.car import CarTwin
    from twin.tower.emulator import Emulator, block_batches, block_streams
    from twin.tower.scenario import load_scenario
    if params is None:
        params = params_mod.load()
    em = Emulator(load_scenario(), params=params)
    n_blocks = int(round(sim_seconds * em.plant.fs_hz / em.batch))
    blocks = [em.step_block() for _ in range(n_blocks)]
    warm = CarTwin(params, blocks[0].dt_ns)  # compile / load the numba cache first
    for b in blocks[:5]:
        for name, data in block_streams(b).items():
            warm.add(name, b.t0_ns, data)
        warm.process()
    def payloads(layout: str) -> list[list[tuple[str, bytes]]]:
        return [[(name, wire.encode(batch))
                 for name, batch in block_batches(b, layout, seq).items()]
                for seq, b in enumerate(blocks)]

    def core() -> float:
        twin = CarTwin(params, blocks[0].dt_ns)
        t = time.perf_counter()
        for b in blocks:
            for name, data in block_streams(b).items():
                twin.add(name, b.t0_ns, data)
            twin.process()
        return time.perf_counter() - t

    def with_wire(rows) -> float:
        twin = CarTwin(params, blocks[0].dt_ns)
        t = time.perf_counter()
        step_with_wire([twin], rows)
        return time.perf_counter() - t

    t_core = min(core() for _ in range(2))
    streams, frames = payloads("streams"), payloads("frames")
    t_wire = min(with_wire(streams) for _ in range(2))
    t_frames = min(with_wire(frames) for _ in range(2))
    return {"sensor_s": sim_seconds, "core_wall_s": round(t_core, 4),
            "cars_per_core": round(sim_seconds / t_core, 1),
            "with_wire_wall_s": round(t_wire, 4),
            "cars_per_core_with_wire": round(sim_seconds / t_wire, 1),
            "frames_wall_s": round(t_frames, 4),
            "cars_per_core_frames": round(sim_seconds / t_frames, 1),
            **wire_cost_us(blocks[0].dt_ns)}


def step_with_wire(twins: list, rows: list[list[tuple[str, bytes]]]) -> None:
    """Step every twin (:class:`~twin.live.car.CarTwin`) on the same blocks as ``twin
    live`` does, its payloads per block ``(stream name, payload)``: each input batch
    decoded and checked (a StreamGuard per twin and stream), added, the twin stepped and
    its output batch encoded."""
    from twin.bus import wire
    from twin.bus.stream import DropLog, StreamGuard
    drops = DropLog()
    guards = [{name: StreamGuard(name, drops, wire.STREAM_KIND[name]) for name, _ in rows[0]}
              for _ in twins]
    for row in rows:
        for twin, guard in zip(twins, guards, strict=True):
            for name, payload in row:
                batch = guard[name].check(payload)
                twin.add(name, batch.t0_ns, batch.data)
                out = twin.process()
                if out is not None:
                    wire.encode(wire.Batch(wire.TWIN_OUTPUT, 0, out.t0_ns, out.dt_ns,
                                           out.published))


def wire_cost_us(dt_ns: int, batches: int = 10_000, runs: int = 7) -> dict:
    """The wire's own cost per 10 x 6 IMU batch, the live twin's block (median of
    ``runs``): a stream guard's check (decode and every check) and an encode."""
    from twin.bus import wire
    from twin.bus.stream import DropLog, StreamGuard
    imu = wire.KIND_BY_NAME["imu"]
    data = np.random.default_rng(0).normal(size=(10, len(imu.channels)))
    made = [wire.Batch(imu, seq, 10**9 + seq * 10 * dt_ns, dt_ns, data, 1)
            for seq in range(batches)]
    payloads = [wire.encode(b) for b in made]

    def check() -> float:
        guard = StreamGuard("bench", DropLog(), imu)
        t = time.perf_counter()
        for payload in payloads:
            guard.check(payload)
        return time.perf_counter() - t

    def encode() -> float:
        t = time.perf_counter()
        for batch in made:
            wire.encode(batch)
        return time.perf_counter() - t

    return {"wire_check_us": round(statistics.median(check() for _ in range(runs))
                                   / batches * 1e6, 2),
            "wire_encode_us": round(statistics.median(encode() for _ in range(runs))
                                    / batches * 1e6, 2)}


def run(bus_seconds: float = 5.0, sim_seconds: float = 20.0) -> dict:
    return {"raw_zenoh": raw_zenoh_latency(bus_seconds),
            "twin": twin_latency(bus_seconds),
            "capacity": cars_per_core(sim_seconds),
            "aim": {"twin_addition_p99_ms": 1.0, "cars_per_core": 50},
            "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}}


def format_report(r: dict) -> str:
    raw, tw, cap = r["raw_zenoh"], r["twin"], r["capacity"]
    lines = [
        f"data-path latency on this machine ({r['machine']['cpus']} cpus), one-way:",
        f"  {'':34s} {'median':>9s} {'p99':>9s} {'n':>7s}",
        f"  {'raw zenoh, 32 B at 1 kHz, idle':34s} {raw['median_ms']:7.3f}ms "
        f"{raw['p99_ms']:7.3f}ms {raw['n']:7d}",
        f"  {'twin sample-to-residual (bus)':34s} {tw['median_ms']:7.3f}ms {tw['p99_ms']:7.3f}ms"
        f" {tw['n']:7d}",
        f"  {'raw two hops, same run':34s} {tw['raw_two_hops_median_ms']:7.3f}ms "
        f"{tw['raw_two_hops_p99_ms']:7.3f}ms {tw['raw_two_hops_n']:7d}",
        f"  {'twin in-process (take->publish)':34s} {tw['twin_in_process_median_ms']:7.3f}"
        f"ms {tw['twin_in_process_p99_ms']:7.3f}ms",
        f"  the twin adds {tw['twin_addition_p99_ms']:.3f} ms to the p99 (aim: under "
        f"{r['aim']['twin_addition_p99_ms']} ms; raw zenoh received {raw['received']}/"
        f"{raw['sent']}; twin lag at the end {tw['lag_ms']} ms, bridged "
        f"{tw['bridged_samples']} samples)",
        f"capacity, one core, {cap['sensor_s']:g} s of one car's 1 kHz data:",
        f"  twin core (align, sledge motion, model step, residual): {cap['core_wall_s']:.3f} s"
        f" -> {cap['cars_per_core']:.0f} cars per core",
        f"  with wire decode/check/encode:                         "
        f"{cap['with_wire_wall_s']:.3f} s -> {cap['cars_per_core_with_wire']:.0f} cars per core",
        f"  the same, one car frame a block:                       "
        f"{cap['frames_wall_s']:.3f} s -> {cap['cars_per_core_frames']:.0f} cars per core",
        f"  wire per 10 x 6 batch: check {cap['wire_check_us']:.2f} us, encode "
        f"{cap['wire_encode_us']:.2f} us",
        f"  (aim: at least {r['aim']['cars_per_core']} cars per core)",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="twin bench live", description=__doc__.split("\n")[0])
    add_arguments(p)
    args = p.parse_args(argv)
    return report(args)


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bus-seconds", type=float, default=5.0,
                   help="seconds of 1 kHz traffic for each latency figure (default 5)")
    p.add_argument("--sim-seconds", type=float, default=20.0,
                   help="seconds of sensor data for the capacity figure (default 20)")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")


def report(args: argparse.Namespace) -> int:
    r = run(args.bus_seconds, args.sim_seconds)
    print(json.dumps(r, indent=2) if args.json else format_report(r))
    return 0


if __name__ == "__main__":
    sys.exit(main())
