"""``twin bench fleet``: what the router, a twin worker, the server as a view and a
recorder cost, and what 1000 cars need.

The measurements are :mod:`twin.live.fleet_measure`'s. The worker and the recorder run
once per sensor layout (``[bridge] layout``): the five streams a block (today's tower
path, the baseline), then one car frame a block, in the same run. Worker and view
together give the cars per core end to end; the twin core alone, on a quiet machine and
under the same load, says how much of a worker's cost is the twin. :func:`fleet_estimate`
turns them into workers, routers, views and recorders for a fleet. The cost of a car to
the router counts its sensor messages in and out to its worker, its twin outputs in and
out to one consumer, and the health; the workers learn of the cars from liveliness
tokens, which cost nothing per batch.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

from twin.live.fleet_measure import (
    BATCHES_PER_S,
    LAYOUTS,
    OUTPUT_STREAMS,
    SENSOR_MESSAGES,
    core_cost,
    recorder_cost,
    throughput,
    view_cost,
    worker_cost,
)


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
        core = core_cost(followed, seconds, layout)
        recorder = recorder_cost(cars, seconds, layout)
        both_ms = worker["worker_cpu_ms_per_car_s"] + view["view_cpu_ms_per_car_s"]
        per_layout[layout] = {
            "worker": worker, "core": core, "recorder": recorder,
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
        w, k, c, f = m["worker"], m["core"], m["recorder"], m["fleet"]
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
            f"  the twin core of {k['cars']} cars in one thread (decode, twin, encode; no "
            f"zenoh): {k['quiet_cpu_us_per_block']:.0f} us CPU per block on a quiet machine "
            f"({k['quiet_cars_per_core']:.0f} cars per core), "
            f"{k['loaded_cpu_us_per_block']:.0f} us while a router, the feeder and a "
            f"worker's bus side without its twin run ({k['loaded_cars_per_core']:.0f} cars "
            f"per core); that bus side {k['bus_side_cpu_ms_per_car_s']:.1f} ms per "
            "car-second",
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
