"""``twin bench serve``: the twin server under load (issue 6), nothing dropped silently.

One run on this machine, every part its own process as in production:

- the tower: one ``twin emulate --cars N`` (default 20 cars, car1..carN, the hub on a
  free loopback port), each car's five 1 kHz streams in batches of 10 (or, with
  ``--layout frames``, one car frame of the five a block);
- the server: a real ``twin serve --no-emulator`` following every car on the bus;
- the browsers: this process, one WebSocket client on ``/api/stream`` per car for the
  first K cars (default 10), and one client loop that GETs ``/api/cars``,
  ``/api/params``, ``/api/model/modes`` and ``/api/comfort?car=..`` in turn (the
  comfort car rotating over all cars) at a fixed request rate.

Two phases: a **baseline** (the server follows the cars, no browser streams; the API
loop alone) and the **load** (the streams and the API loop together, ``--duration``
seconds, default 60). Figures:

- API latency per endpoint, median and p99, in each phase, and the load/baseline ratio
  of the medians; failed requests counted by status;
- per stream: messages per second, the longest wait between two messages, and the
  samples it did not receive, split into those the server's ``dropped`` counter
  reports and the **unexplained** rest (sensor time holes between consecutive messages
  that the counter does not cover: must be 0);
- the twin's health from ``/api/cars`` at the end: drops by reason, missing (gap)
  batches, bridged samples, lag, in-process latency; and the samples the emulator made
  per car against those the twin processed;
- the emulator's own lateness (it says when it cannot keep real time), the CPU each
  process used in each phase (cores = CPU seconds / wall seconds), and the CPU each
  used per second of sensor data the twin processed: the cores real time needs, a
  figure that holds even when the machine is shared and the run falls behind.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import re
import secrets
import sys
import tempfile
import time
from collections import Counter, defaultdict
from dataclasses import dataclass, field

import numpy as np

from twin.procs import Child, free_port, process_cpu_s
from twin.tower.scenario import LAYOUTS

TOWER = "rottweil"
ENDPOINTS = ("/api/cars", "/api/params", "/api/model/modes", "/api/comfort")



def start_emulator(hub: str, cars: int, step_batches: int, layout: str = "streams") -> Child:
    em = Child.twin("twin emulate", ["emulate", "--cars", str(cars), "--step-batches",
                                str(step_batches), "--layout", layout, "--hub", hub,
                                "--wait", "180", "--peers", "1", "--json"])
    em.wait_line("twin emulate:", 120)
    return em


def start_server(hub: str, port: int, viser_port: int, data_dir: str, token: str) -> Child:
    srv = Child.twin("twin serve", ["serve", "--no-emulator", "--hub", hub, "--host", "127.0.0.1",
                               "--port", str(port), "--viser-port", str(viser_port),
                               "--data-dir", data_dir, "--token", token])
    srv.wait_line("dashboard:", 180)
    return srv


# ---- statistics ---------------------------------------------------------------------------

def latency_ms(values_s: list[float]) -> dict:
    a = np.asarray(values_s, dtype=float) * 1e3
    if a.size == 0:
        return {"n": 0, "median_ms": None, "p99_ms": None, "max_ms": None}
    return {"n": int(a.size), "median_ms": round(float(np.median(a)), 2),
            "p99_ms": round(float(np.quantile(a, 0.99)), 2),
            "max_ms": round(float(a.max()), 2)}


# ---- the browsers: API loop and streams ----------------------------------------------------

@dataclass
class ApiResults:
    latency_s: dict[str, list[float]] = field(default_factory=lambda: defaultdict(list))
    failures: dict[str, Counter] = field(default_factory=lambda: defaultdict(Counter))
    errors: list[str] = field(default_factory=list)  # connection errors, as raised

    def summary(self) -> dict:
        out = {ep: {**latency_ms(self.latency_s[ep]), "failed": dict(self.failures[ep])}
               for ep in ENDPOINTS}
        return {**out, "connection_errors": self.errors[:10]}


def api_request(k: int, cars: list[str], comfort_window_s: float) -> tuple[str, str]:
    """The k-th request of the loop: (endpoint, path with query)."""
    ep = ENDPOINTS[k % len(ENDPOINTS)]
    if ep == "/api/comfort":
        car = cars[(k // len(ENDPOINTS)) % len(cars)]
        return ep, f"{ep}?car={car}&window_s={comfort_window_s:g}"
    return ep, ep


async def api_loop(base_url: str, cars: list[str], rate_hz: float, comfort_window_s: float,
                   until: float) -> ApiResults:
    """GET the endpoints in turn at ``rate_hz`` requests per second (0: back to back)."""
    import httpx
    res = ApiResults()
    async with httpx.AsyncClient(base_url=base_url, timeout=30.0) as client:
        k, due, previous = 0, time.perf_counter(), "none"
        while time.perf_counter() < until:
            ep, path = api_request(k, cars, comfort_window_s)
            t0 = time.perf_counter()
            try:
                r = await client.get(path)
                status = r.status_code
            except httpx.HTTPError as exc:
                status = type(exc).__name__
                res.errors.append(f"{ep}: {status} {exc} (after {previous})"[:200])
            res.latency_s[ep].append(time.perf_counter() - t0)
            previous = f"{ep} {status}"
            if status != 200:
                res.failures[ep][str(status)] += 1
            k += 1
            if rate_hz > 0:
                due += 1.0 / rate_hz
                await asyncio.sleep(max(0.0, due - time.perf_counter()))
            else:
                await asyncio.sleep(0)
    return res


@dataclass
class StreamResults:
    car: str
    messages: int = 0
    arrivals_s: list[float] = field(default_factory=list)
    hole_samples: int = 0  # samples missing between consecutive messages (sensor time)
    dropped_first: int | None = None
    dropped_last: int = 0
    decimation: int = 0
    error: str | None = None

    def summary(self, wall_s: float) -> dict:
        gaps = np.diff(self.arrivals_s[1:]) if len(self.arrivals_s) > 2 else np.zeros(0)
        counted = self.dropped_last - (self.dropped_first or 0)
        return {"car": self.car, "messages": self.messages,
                "rate_hz": round(self.messages / wall_s, 2) if wall_s > 0 else None,
                "gap_max_s": round(float(gaps.max()), 3) if gaps.size else None,
                "gap_p99_s": round(float(np.quantile(gaps, 0.99)), 3) if gaps.size else None,
                "missing_samples": self.hole_samples, "dropped_counted": counted,
                "unexplained_samples": self.hole_samples - counted,
                "decimation": self.decimation, "error": self.error}


class HoleCounter:
    """Samples missing between consecutive stream messages, from sensor time: two
    adjacent block means of ``decimation`` samples lie ``decimation`` sample intervals
    apart, so a longer step holes out the samples in between."""

    def __init__(self):
        self.sample_s: float | None = None
        self.last_t: float | None = None

    def missing(self, t_s: list[float], decimation: int) -> int:
        if not t_s:
            return 0
        if self.sample_s is None and len(t_s) > 1:
            self.sample_s = float(np.median(np.diff(t_s))) / decimation
        missing = 0
        if self.last_t is not None and self.sample_s:
            missing = max(0, round((t_s[0] - self.last_t) / self.sample_s) - decimation)
        self.last_t = t_s[-1]
        return missing


async def stream_client(ws_url: str, car: str, until: float) -> StreamResults:
    """One browser on ``/api/stream?car=..``: counts messages, waits, holes, drops."""
    from websockets.asyncio.client import connect
    res = StreamResults(car)
    holes = HoleCounter()
    try:
        async with connect(f"{ws_url}?car={car}&rate_hz=50", max_size=None) as ws:
            while (left := until - time.perf_counter()) > 0:
                try:
                    raw = await asyncio.wait_for(ws.recv(), timeout=left)
                except TimeoutError:
                    break
                res.arrivals_s.append(time.perf_counter())
                msg = json.loads(raw)
                res.messages += 1
                res.decimation = msg["decimation"]
                res.hole_samples += holes.missing(msg["t_s"], msg["decimation"])
                if res.dropped_first is None:
                    res.dropped_first = msg["dropped"]
                res.dropped_last = msg["dropped"]
    except Exception as exc:  # a stream that fails is a figure, not a crash of the bench
        res.error = f"{type(exc).__name__}: {exc}"
    return res


async def browsers(base_url: str, cars: list[str], streams: int, seconds: float,
                   rate_hz: float, comfort_window_s: float) -> tuple[ApiResults, list]:
    ws_url = base_url.replace("http://", "ws://") + "/api/stream"
    until = time.perf_counter() + seconds
    clients = [stream_client(ws_url, car, until) for car in cars[:streams]]
    api = api_loop(base_url, cars, rate_hz, comfort_window_s, until)
    api_res, *stream_res = await asyncio.gather(api, *clients)
    return api_res, stream_res


# ---- the server's view: cars and their health -----------------------------------------------

def get_json(base_url: str, path: str):
    import httpx
    r = httpx.get(base_url + path, timeout=30.0)
    r.raise_for_status()
    return r.json()


def wait_for_cars(base_url: str, cars: list[str], min_samples: int, timeout_s: float) -> None:
    """Until every car is on /api/cars with at least ``min_samples`` buffered."""
    deadline = time.monotonic() + timeout_s
    seen: dict = {}
    while time.monotonic() < deadline:
        seen = {c["car"]: c.get("samples_buffered", 0) for c in get_json(base_url,
                                                                          "/api/cars")}
        if all(seen.get(car, 0) >= min_samples for car in cars):
            return
        time.sleep(0.5)
    raise RuntimeError(f"cars not ready within {timeout_s} s: {seen}")


def twin_health(cars_json: list[dict]) -> dict:
    """Every count of /api/cars health summed over the cars, and the worst lag."""
    drops: Counter = Counter()
    missing, bridged = 0, 0
    late, resets = 0, 0
    for c in cars_json:
        h = c["health"]
        for reasons in h["drops"].values():
            drops.update(reasons)
        missing += sum(h["missing_batches"].values())
        bridged += sum(h["bridged_samples"].values())
        late += h["late_batches"]
        resets += h["resets"]
    healths = [c["health"] for c in cars_json]
    return {"cars": len(cars_json), "drops_by_reason": dict(drops),
            "missing_batches": missing, "bridged_samples": bridged,
            "late_batches": late, "resets": resets,
            "lag_s_max": max((h["lag_s"] for h in healths), default=None),
            "latency_median_ms_max": max((h["latency_median_s"] * 1e3 for h in healths),
                                         default=None),
            "latency_p99_ms_max": max((h["latency_p99_s"] * 1e3 for h in healths),
                                      default=None),
            "samples": {c["car"]: c["health"]["samples"] for c in cars_json}}


EXCEPTION_LINE = re.compile(r"^[A-Za-z_][\w.]*(Error|Exception|Exit)\b.*")


def server_errors(stderr_lines: list[str]) -> dict:
    """Tracebacks the server logged, and their distinct exception lines (a 500 answer
    comes with one)."""
    exceptions = Counter(line[:200] for line in stderr_lines if EXCEPTION_LINE.match(line))
    starts = [i for i, line in enumerate(stderr_lines) if line.startswith("Traceback")]
    first = []
    if starts:
        for line in stderr_lines[starts[0]:]:
            first.append(line)
            if EXCEPTION_LINE.match(line):
                break
    return {"tracebacks": len(starts), "exceptions": dict(exceptions.most_common(5)),
            "first_traceback": first[-12:]}


def samples_accounting(emulator: dict, health: dict) -> dict:
    """Samples the emulator made per car against the samples the twin processed."""
    made = emulator.get("samples", 0)  # {} when the emulator printed no summary
    behind = {car: made - n for car, n in health["samples"].items()}
    return {"emulator_samples_per_car": made,
            "twin_samples_min": min(health["samples"].values(), default=0),
            "not_processed_max": max(behind.values(), default=None),
            "cars_missing": sorted(set(emulator.get("cars", {})) - set(health["samples"]))}


# ---- the run ------------------------------------------------------------------------------

@dataclass(frozen=True)
class Settings:
    duration_s: float = 60.0
    baseline_s: float = 10.0
    cars: int = 20
    streams: int = 10
    api_rate_hz: float = 10.0
    comfort_window_s: float = 10.0
    step_batches: int = 10
    layout: str = "streams"  # the emulator's [bridge] layout: five streams, or frames

    @property
    def car_names(self) -> list[str]:
        return [f"{TOWER}/car{i}" for i in range(1, self.cars + 1)]


@dataclass
class System:
    emulator: Child
    server: Child
    base_url: str

    def cpu_s(self) -> dict[str, float]:
        return {"emulator": self.emulator.cpu_s(), "server": self.server.cpu_s(),
                "bench": process_cpu_s(os.getpid())}


def start_system(s: Settings, data_dir: str, started: list[Child]) -> System:
    """The emulator (the hub; it waits for the server's subscription before its first
    sample, so the twin sees every sample), then the server; ``started`` collects
    them for the clean-up."""
    hub = f"tcp/127.0.0.1:{free_port()}"
    port = free_port()
    em = start_emulator(hub, s.cars, s.step_batches, s.layout)
    started.append(em)
    srv = start_server(hub, port, free_port(), data_dir, secrets.token_hex(8))
    started.append(srv)
    base_url = f"http://127.0.0.1:{port}"
    wait_for_cars(base_url, s.car_names, int(s.comfort_window_s * 1000) + 100, 120)
    return System(em, srv, base_url)


def warm_up(base_url: str, cars: list[str], comfort_window_s: float) -> None:
    """Each endpoint once, not counted: the first call builds caches (the linearized
    model, the comfort filters)."""
    import httpx
    for k in range(len(ENDPOINTS)):
        httpx.get(base_url + api_request(k, cars, comfort_window_s)[1], timeout=60.0)


@dataclass
class Phase:
    api: ApiResults
    streams: list[StreamResults]
    wall_s: float
    cpu_s: dict[str, float]  # CPU seconds each process used in the phase
    sensor_s: float  # seconds of sensor data the twin processed in the phase

    def cpu_figures(self) -> dict:
        per_sensor = {k: round(v / self.sensor_s, 2) if self.sensor_s > 0 else None
                      for k, v in self.cpu_s.items()}
        return {"real_time_factor": round(self.sensor_s / self.wall_s, 3),
                "cpu_cores": {k: round(v / self.wall_s, 2) for k, v in self.cpu_s.items()},
                "cpu_s_per_sensor_s": per_sensor}


def run_phase(system: System, s: Settings, streams: int, seconds: float) -> Phase:
    cpu0, sensor0, t0 = system.cpu_s(), sensor_seconds(system.base_url), time.perf_counter()
    api, stream_res = asyncio.run(browsers(system.base_url, s.car_names, streams, seconds,
                                           s.api_rate_hz, s.comfort_window_s))
    wall, cpu = time.perf_counter() - t0, system.cpu_s()
    return Phase(api, stream_res, wall, {k: cpu[k] - cpu0[k] for k in cpu},
                 sensor_seconds(system.base_url) - sensor0)


def measure(system: System, s: Settings) -> dict:
    """The baseline (API loop alone), then the load (streams and API loop)."""
    warm_up(system.base_url, s.car_names, s.comfort_window_s)
    baseline = run_phase(system, s, 0, s.baseline_s)
    load = run_phase(system, s, s.streams, s.duration_s)
    return {"api": {"baseline": baseline.api.summary(), "load": load.api.summary()},
            "streams": [st.summary(load.wall_s) for st in load.streams],
            "cpu": {"baseline": baseline.cpu_figures(), "load": load.cpu_figures()}}


def sensor_seconds(base_url: str) -> float:
    """Seconds of sensor data the twin has processed, averaged over the cars."""
    cars = get_json(base_url, "/api/cars")
    if not cars:
        return 0.0
    return float(np.mean([c["health"]["samples"] / (c["fs_hz"] or 1000.0) for c in cars]))


def finish(system: System) -> dict:
    """Stop the emulator (its summary), let the twin work off its queue, read health."""
    system.emulator.interrupt_and_wait()
    emulator = json.loads(system.emulator.out[-1]) if system.emulator.out else {}
    time.sleep(2.0)
    health = twin_health(get_json(system.base_url, "/api/cars"))
    return {"twin": health, "samples": samples_accounting(emulator, health),
            "emulator": {k: emulator.get(k) for k in (
                "blocks", "messages", "dropped_by_bridge", "wall_s", "cpu_s",
                "behind_s_max", "late_batches")}}


def run(s: Settings) -> dict:
    started: list[Child] = []
    with tempfile.TemporaryDirectory(prefix="twin-bench-serve-") as data_dir:
        try:
            system = start_system(s, data_dir, started)
            figures = measure(system, s)
            figures.update(finish(system))
        finally:
            for child in reversed(started):
                child.stop()
    return {"setup": {"cars": s.cars, "streams": s.streams, "duration_s": s.duration_s,
                      "baseline_s": s.baseline_s, "api_rate_hz": s.api_rate_hz,
                      "comfort_window_s": s.comfort_window_s,
                      "emulator_step_batches": s.step_batches, "layout": s.layout},
            **figures, "server_errors": server_errors(system.server.err),
            "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}}


# ---- the report ---------------------------------------------------------------------------

def _ms(v) -> str:
    return f"{v:8.1f}" if v is not None else "       -"


def _ratio(load, base) -> str:
    return f"{load / base:6.2f}" if load and base else "     -"


def api_lines(r: dict) -> list[str]:
    base, load = r["api"]["baseline"], r["api"]["load"]
    lines = [f"  {'endpoint':18s} {'base p50':>8s} {'base p99':>8s} {'load p50':>8s} "
             f"{'load p99':>8s} {'ratio':>6s} {'n':>5s}  failed"]
    for ep in ENDPOINTS:
        b, x = base[ep], load[ep]
        failed = {**{f"base {k}": v for k, v in b["failed"].items()},
                  **{f"load {k}": v for k, v in x["failed"].items()}}
        lines.append(f"  {ep:18s} {_ms(b['median_ms'])} {_ms(b['p99_ms'])} "
                     f"{_ms(x['median_ms'])} {_ms(x['p99_ms'])} "
                     f"{_ratio(x['median_ms'], b['median_ms'])} {x['n']:5d}  "
                     f"{failed or 0}")
    return lines


def stream_lines(r: dict) -> list[str]:
    lines = [f"  {'car':16s} {'msg/s':>6s} {'gap max':>8s} {'missing':>8s} {'counted':>8s} "
             f"{'unexpl.':>8s}"]
    for s in r["streams"]:
        gap = f"{s['gap_max_s']:7.3f}s" if s["gap_max_s"] is not None else "       -"
        lines.append(f"  {s['car']:16s} {s['rate_hz'] or 0:6.2f} {gap} "
                     f"{s['missing_samples']:8d} {s['dropped_counted']:8d} "
                     f"{s['unexplained_samples']:8d}" + (f"  {s['error']}" if s["error"]
                                                         else ""))
    return lines


def format_report(r: dict) -> str:
    su, tw, sa, em = r["setup"], r["twin"], r["samples"], r["emulator"]
    cpu, base_cpu = r["cpu"]["load"], r["cpu"]["baseline"]
    lines = [
        f"twin serve under load on this machine ({r['machine']['cpus']} cpus): "
        f"{su['cars']} cars on the bus, {su['streams']} browser streams, "
        f"{su['duration_s']:g} s (baseline {su['baseline_s']:g} s without streams), "
        f"API loop {su['api_rate_hz']:g} requests/s",
        "API latency (ms):", *api_lines(r),
        "browser streams (/api/stream, rate_hz=50):", *stream_lines(r),
        f"twin ({tw['cars']} cars): drops {tw['drops_by_reason'] or 0}, missing batches "
        f"{tw['missing_batches']}, bridged samples {tw['bridged_samples']}, late batches "
        f"{tw['late_batches']}, resets {tw['resets']}",
        f"  lag at the end {tw['lag_s_max']:.3f} s (worst car); in-process latency median "
        f"{tw['latency_median_ms_max']:.2f} ms, p99 {tw['latency_p99_ms_max']:.2f} ms "
        "(worst car)" if tw["lag_s_max"] is not None else "  no car on /api/cars",
        f"  samples per car: emulator {sa['emulator_samples_per_car']}, twin at least "
        f"{sa['twin_samples_min']} (not processed at most {sa['not_processed_max']}); "
        f"cars missing {sa['cars_missing'] or 'none'}",
        f"emulator: {em['messages']} messages, behind real time at worst "
        f"{em['behind_s_max'] or 0:.3f} s ({em['late_batches']} batches more than one batch "
        f"late), dropped by bridge {em['dropped_by_bridge']}",
        f"server errors: {r['server_errors']['tracebacks']} tracebacks "
        f"{r['server_errors']['exceptions'] or ''}",
        f"cpu during the load (cores used): emulator {cpu['cpu_cores']['emulator']}, "
        f"server {cpu['cpu_cores']['server']}, bench clients {cpu['cpu_cores']['bench']}; "
        f"the twin processed {cpu['real_time_factor']:.2f} s of sensor data per second",
        f"cpu per second of sensor data (cores real time needs): emulator "
        f"{cpu['cpu_s_per_sensor_s']['emulator']}, server {cpu['cpu_s_per_sensor_s']['server']}"
        f" (baseline without streams: server {base_cpu['cpu_s_per_sensor_s']['server']})",
    ]
    return "\n".join(lines)


# ---- command line -------------------------------------------------------------------------

def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--duration", type=float, default=60.0, metavar="S",
                   help="seconds of load: streams and API loop together (default 60)")
    p.add_argument("--baseline", type=float, default=10.0, metavar="S",
                   help="seconds of the API loop alone before the streams (default 10)")
    p.add_argument("--cars", type=int, default=20, help="cars on the bus (default 20)")
    p.add_argument("--streams", type=int, default=10,
                   help="browser streams, one per car (default 10)")
    p.add_argument("--api-rate", type=float, default=10.0, metavar="HZ",
                   help="GET requests per second of the API loop (0: back to back; "
                        "default 10)")
    p.add_argument("--comfort-window", type=float, default=10.0, metavar="S",
                   help="window_s of the /api/comfort requests (default 10)")
    p.add_argument("--step-batches", type=int, default=10, metavar="K",
                   help="the emulator's --step-batches (default 10)")
    p.add_argument("--layout", choices=LAYOUTS, default="streams",
                   help="the cars' sensors as five streams a block (default) or one car "
                        "frame a block")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")


def report(args: argparse.Namespace) -> int:
    if args.streams > args.cars:
        from twin.errors import InputError
        raise InputError(f"--streams {args.streams} > --cars {args.cars}: one stream per car")
    r = run(Settings(args.duration, args.baseline, args.cars, args.streams, args.api_rate,
                     args.comfort_window, args.step_batches, args.layout))
    print(json.dumps(r, indent=2) if args.json else format_report(r))
    return 0


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="twin bench serve", description=__doc__.split("\n")[0])
    add_arguments(p)
    return report(p.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
