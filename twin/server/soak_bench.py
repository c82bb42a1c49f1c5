"""``twin bench soak``: ``twin serve`` for a long stretch, its memory and file
descriptors flat after a warm-up and no sample lost (issue 14).

Real processes on loopback, as in ``twin bench serve`` (whose pieces this reuses):

- the tower: one ``twin emulate --cars N`` (``[soak_bench] cars``, 5 by default; the
  demo scenario, five 1 kHz streams per car, the hub on a free port; it waits for the
  server's subscriptions, so the twin sees every sample it makes);
- the server: ``twin serve --no-emulator`` following every car, the 3D view on;
- the dashboard streaming: headless Chromium (``$TWIN_CHROMIUM`` or ``[soak_bench]
  chromium``) on the dashboard's default view (the Live tab, the first car, polling
  cars and health), its WebSocket frames counted here; and one WebSocket client of
  ``/api/stream`` per car reading as the dashboard does (``rate_hz`` the dashboard's
  default), so every car's samples are counted to the browser.

Every ``[soak_bench] sample_s`` it reads from ``/proc`` the server's and the emulator's
resident memory (VmRSS), open file descriptors, threads and CPU, and from the API and
the streams each car's samples and every loss counter on the path: the bus's sequence
gaps (``missing_batches``) and drops by reason, samples the twin bridged by holding a
value, samples the twin lost its place in (``late_batches``, ``resets``), a stream's
holes in sensor time and its ``dropped`` counter, a car ``failed`` or the health
``degraded``. At the end the emulator stops, the twin works off its queue and the
samples the emulator made per car are set against those the twin processed (the twin
stays ``LOOKAHEAD`` samples behind its input).

The figures: warm-up, RSS and descriptors at its end and at the end, the least-squares
slope of RSS (MiB per 10 min) and of descriptors over the samples after the warm-up,
samples delivered and lost per car, and a verdict, ``flat`` or ``grows`` against
``[soak_bench]``'s bounds. Exit code 0 only for flat with nothing lost.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import secrets
import sys
import tempfile
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.procs import Child, free_port, process_cpu_s, wait_for
from twin.server.bench import (
    TOWER,
    HoleCounter,
    server_errors,
    start_emulator,
    start_server,
    wait_for_cars,
)
from twin.server.stop_bench import alive, children

MIB = 1024 * 1024
SLOPE_PER_S = 600.0  # slopes are given per 10 minutes


def bench_settings() -> dict:
    """``[soak_bench]``, with ``warmup_s``: the server's ``[live] buffer_s`` (each car's
    ring of samples is allocated at once but its pages are only resident once written,
    so the server's memory grows until the rings are full) plus ``warmup_after_buffer_s``."""
    from twin.server.config import load_config
    config = load_config(None)
    settings = dict(config["soak_bench"])
    settings["warmup_s"] = config["live"]["buffer_s"] + settings["warmup_after_buffer_s"]
    return settings


# ---- /proc ----------------------------------------------------------------------------------

def proc_figures(pid: int) -> dict | None:
    """Resident memory (MiB), open file descriptors, threads and CPU seconds of ``pid``;
    None once it has ended."""
    if not alive(pid):
        return None
    try:
        status = dict(line.split(":", 1) for line in
                      Path(f"/proc/{pid}/status").read_text().splitlines() if ":" in line)
        fds = len(os.listdir(f"/proc/{pid}/fd"))
    except OSError:
        return None
    return {"rss_mib": round(int(status["VmRSS"].split()[0]) * 1024 / MIB, 3), "fds": fds,
            "threads": int(status["Threads"]), "cpu_s": round(process_cpu_s(pid), 2)}


def browser_figures() -> dict | None:
    """Resident memory (MiB, summed) and CPU seconds of the Chromium processes this
    process started (the dashboard), None without any."""
    pids, todo = [], children(os.getpid())
    while todo:
        pid = todo.pop()
        with contextlib.suppress(OSError):
            if b"chrom" in Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")[0]:
                pids.append(pid)
        todo += children(pid)
    figs = [f for f in map(proc_figures, pids) if f is not None]
    if not figs:
        return None
    return {"processes": len(figs), "rss_mib": round(sum(f["rss_mib"] for f in figs), 1),
            "cpu_s": round(sum(f["cpu_s"] for f in figs), 2)}


# ---- the streams: one client per car, and the dashboard in Chromium --------------------------

@dataclass
class StreamCount:
    """What one reader of ``/api/stream`` got: samples (block means times their
    decimation), holes in sensor time between messages, the server's ``dropped``."""

    car: str
    messages: int = 0
    samples: int = 0
    holes: int = 0
    dropped: int = 0
    first_t_s: float | None = None
    last_t_s: float | None = None
    error: str | None = None
    counter: HoleCounter = field(default_factory=HoleCounter, repr=False)

    def take(self, msg: dict) -> None:
        t = msg.get("t_s") or []
        d = int(msg.get("decimation") or 1)
        self.messages += 1
        self.samples += len(t) * d
        self.holes += self.counter.missing(t, d)
        self.dropped = max(self.dropped, int(msg.get("dropped") or 0))
        if t:
            self.first_t_s = t[0] if self.first_t_s is None else self.first_t_s
            self.last_t_s = t[-1]

    @property
    def lost(self) -> int:
        return self.holes + self.dropped + (1 if self.error else 0)

    def summary(self) -> dict:
        return {"messages": self.messages, "samples": self.samples, "holes": self.holes,
                "dropped": self.dropped, "error": self.error,
                "sensor_span_s": None if self.first_t_s is None
                else round(self.last_t_s - self.first_t_s, 3)}


async def read_stream(ws_url: str, count: StreamCount, rate_hz: float) -> None:
    """Read ``/api/stream`` for ``count.car`` until cancelled; a stream that ends or
    fails before is an error (a loss: the dashboard would have gone blank)."""
    from websockets.asyncio.client import connect
    try:
        async with connect(f"{ws_url}?car={count.car}&rate_hz={rate_hz:g}",
                           max_size=None) as ws:
            async for raw in ws:
                count.take(json.loads(raw))
        count.error = "the stream ended"
    except asyncio.CancelledError:
        raise
    except Exception as exc:  # a figure of the run, not its end
        count.error = f"{type(exc).__name__}: {exc}"[:200]


@dataclass
class Dashboard:
    """Headless Chromium on the dashboard; its stream frames are counted as they arrive."""

    count: StreamCount | None = None
    console_errors: list[str] = field(default_factory=list)
    stream_urls: list[str] = field(default_factory=list)
    _pw: object = None
    browser: object = None
    page: object = None

    def frame(self, payload) -> None:
        try:
            msg = json.loads(payload)
        except (TypeError, ValueError):
            return
        if not isinstance(msg, dict) or "t_s" not in msg:
            return
        if self.count is None:
            self.count = StreamCount(msg.get("car", "?"))
        if msg.get("car") == self.count.car:
            self.count.take(msg)

    def on_websocket(self, ws) -> None:
        if "/api/stream" in ws.url:
            self.stream_urls.append(ws.url)
            ws.on("framereceived", self.frame)

    def on_console(self, msg) -> None:
        if msg.type == "error":
            self.console_errors.append(msg.text[:200])

    async def open(self, url: str, chromium: str) -> None:
        from playwright.async_api import async_playwright
        self._pw = await async_playwright().start()
        # no WebGL needed: the default view draws uPlot canvases; the 3D view's tab
        # (the only WebGL) is not opened, as on a dashboard left on its first tab
        self.browser = await self._pw.chromium.launch(
            executable_path=chromium,
            args=["--headless", "--no-sandbox", "--disable-gpu",
                  "--disable-background-networking", "--disable-component-update",
                  "--disable-sync", "--no-first-run"])
        self.page = await self.browser.new_page(viewport={"width": 1400, "height": 900})
        self.page.on("websocket", self.on_websocket)
        self.page.on("console", self.on_console)
        self.page.on("pageerror", lambda exc: self.console_errors.append(f"pageerror: {exc}"))
        await self.page.goto(url)

    async def close(self) -> dict:
        shown = None
        with contextlib.suppress(Exception):
            shown = await self.page.evaluate(
                "() => ({messages: window.twinLive.stats.messages, "
                "dropped: window.twinLive.stats.dropped, "
                "points: Number(document.querySelector('#live-plots').dataset.points)})")
        for part in (self.browser, self._pw):
            with contextlib.suppress(Exception):
                await (part.close() if part is self.browser else part.stop())
        return {"stream": None if self.count is None else
                {"car": self.count.car, **self.count.summary()},
                "page_stats": shown, "console_errors": self.console_errors[:10],
                "stream_connections": len(self.stream_urls)}


def chromium_path(settings: dict) -> str | None:
    import shutil
    path = os.environ.get("TWIN_CHROMIUM", settings["chromium"])
    return path if (Path(path).is_file() or shutil.which(path)) else None


# ---- the server's counters -------------------------------------------------------------------

def car_counters(entry: dict) -> dict:
    """The loss counters of one ``/api/cars`` entry, summed over its streams."""
    h = entry["health"]
    return {"samples": h["samples"], "status": entry["status"],
            "missing_batches": sum(h["missing_batches"].values()),
            "dropped_batches": sum(sum(r.values()) for r in h["drops"].values()),
            "drops_by_reason": {reason: n for r in h["drops"].values()
                                for reason, n in r.items()},
            "bridged_samples": sum(h["bridged_samples"].values()),
            "late_batches": h["late_batches"], "resets": h["resets"],
            "failures": h["failures"], "restarts": h["restarts"], "lag_s": h["lag_s"]}


def twin_lost(c: dict) -> int:
    """Every count that says a sample did not take its way (batches count as one each:
    the verdict is on zero, and one loss may show on more than one counter)."""
    return (c["missing_batches"] + c["dropped_batches"] + c["bridged_samples"]
            + c["late_batches"] + c["resets"] + c["failures"] + c["restarts"])


# ---- the run ---------------------------------------------------------------------------------

@dataclass
class System:
    emulator: Child
    server: Child
    base_url: str
    token: str
    cars: list[str]


def start_system(cars: int, settings: dict, data_dir: str, started: list[Child]) -> System:
    hub = f"tcp/127.0.0.1:{free_port()}"
    port = free_port()
    em = start_emulator(hub, cars, settings["emulator_step_batches"])
    started.append(em)
    token = secrets.token_hex(8)
    srv = start_server(hub, port, free_port(), data_dir, token)
    started.append(srv)
    base_url = f"http://127.0.0.1:{port}"
    names = [f"{TOWER}/car{i}" for i in range(1, cars + 1)]
    wait_for_cars(base_url, names, 1, settings["ready_timeout_s"])
    # the soak starts once the twin keeps up: building the cars' twins at their first
    # batches queues seconds of data, which a loaded machine takes a while to work off
    wait_for(lambda: caught_up(base_url, names, settings["ready_stale_s"]),
             settings["ready_timeout_s"], f"every car's data less than "
             f"{settings['ready_stale_s']:g} s old in the twin", poll_s=settings["drain_poll_s"])
    return System(em, srv, base_url, token, names)


def caught_up(base_url: str, names: list[str], stale_s: float) -> bool:
    import httpx
    entries = {c["car"]: c for c in httpx.get(base_url + "/api/cars", timeout=30.0).json()}
    return all(n in entries and entries[n]["stale_s"] < stale_s for n in names)


async def get_json(client, path: str, errors: list[str]):
    """GET ``path``; a transport error is retried once on a new connection (and kept in
    ``errors``): an idle keep-alive connection the server closed is not its failure."""
    import httpx
    for attempt in range(2):
        try:
            r = await client.get(path)
            r.raise_for_status()
            return r.json()
        except httpx.TransportError as exc:
            errors.append(f"{path}: {type(exc).__name__} {exc}"[:200])
            if attempt:
                raise


async def sample(client, system: System, t0: float, streams: list[StreamCount],
                 dashboard: Dashboard | None, errors: list[str]) -> dict:
    entries = await get_json(client, "/api/cars", errors)
    cars = {c["car"]: car_counters(c) for c in entries}
    health = await get_json(client, "/api/health", errors)
    per_car = {}
    for st in streams:
        c = cars.get(st.car)
        per_car[st.car] = {"twin_samples": None if c is None else c["samples"],
                           "stream_samples": st.samples,
                           "lost": st.lost + (0 if c is None else twin_lost(c))
                           + (0 if c is None or c["status"] == "running" else 1)}
    out = {"t_s": round(time.monotonic() - t0, 2),
           "server": proc_figures(system.server.proc.pid),
           "emulator": proc_figures(system.emulator.proc.pid),
           "health": health["status"], "reasons": health.get("reasons", []),
           # wall seconds since the batch the twin works on arrived: its queue's delay
           "stale_s_max": round(max((c["stale_s"] for c in entries), default=0.0), 3),
           "cars": per_car}
    if dashboard is not None:
        out["browser"] = browser_figures()
        out["dashboard_samples"] = None if dashboard.count is None else dashboard.count.samples
    return out


async def soak(system: System, seconds: float, settings: dict, use_browser: bool,
               progress) -> tuple[list[dict], list[StreamCount], dict | None, list[str]]:
    import httpx
    ws_url = system.base_url.replace("http://", "ws://") + "/api/stream"
    streams = [StreamCount(car) for car in system.cars]
    tasks = [asyncio.create_task(read_stream(ws_url, st, settings["stream_rate_hz"]))
             for st in streams]
    dashboard = None
    if use_browser:
        dashboard = Dashboard()
        await dashboard.open(f"{system.base_url}/?token={system.token}",
                             chromium_path(settings))
    samples: list[dict] = []
    api_errors: list[str] = []
    t0 = time.monotonic()
    try:
        # idle connections are dropped before uvicorn's keep-alive of 5 s closes them
        # under a request that reuses one (a sample_s of 5 s raced it)
        limits = httpx.Limits(keepalive_expiry=settings["keepalive_s"])
        async with httpx.AsyncClient(base_url=system.base_url, timeout=30.0,
                                     limits=limits) as client:
            k = 0
            while True:
                try:
                    samples.append(await sample(client, system, t0, streams, dashboard,
                                                api_errors))
                    progress(samples[-1])
                except (httpx.HTTPError, ValueError) as exc:  # kept; the server may live on
                    api_errors.append(f"sample at {time.monotonic() - t0:.1f} s failed: "
                                      f"{type(exc).__name__} {exc}"[:200])
                if not alive(system.server.proc.pid) or time.monotonic() - t0 >= seconds:
                    break
                k += 1
                await asyncio.sleep(max(0.0, t0 + k * settings["sample_s"] - time.monotonic()))
    finally:
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        browser = await dashboard.close() if dashboard is not None else None
    return samples, streams, browser, api_errors


def drain(system: System, settings: dict) -> dict:
    """Stop the emulator (its summary: the samples it made per car), then wait until the
    twin's count stands still (its queue worked off); the cars' counters then."""
    import httpx
    system.emulator.interrupt_and_wait()
    try:
        made = json.loads(system.emulator.out[-1])
    except (IndexError, ValueError):
        made = {}
    last, deadline = None, time.monotonic() + settings["drain_timeout_s"]
    cars: dict = {}
    while time.monotonic() < deadline:
        cars = {c["car"]: car_counters(c) for c in
                httpx.get(system.base_url + "/api/cars", timeout=30.0).json()}
        now = {k: v["samples"] for k, v in cars.items()}
        if now == last:
            break
        last = now
        time.sleep(settings["drain_poll_s"])
    return {"emulator": made, "cars": cars}


def slope(ts: list[float], ys: list[float]) -> float | None:
    """Least-squares slope per 10 minutes; None with fewer than three points."""
    if len(ts) < 3:
        return None
    return float(np.polyfit(np.asarray(ts), np.asarray(ys, float), 1)[0] * SLOPE_PER_S)


def process_figures(samples: list[dict], who: str, warmup_s: float) -> dict:
    rows = [(s["t_s"], s[who]) for s in samples if s[who] is not None]
    after = [(t, f) for t, f in rows if t >= warmup_s]
    if not rows:
        return {"samples": 0}
    start, end = rows[0][1], rows[-1][1]
    at_warm = after[0][1] if after else None
    t_after = [t for t, _ in after]
    return {"samples_after_warmup": len(after),
            "rss_mib": {"start": start["rss_mib"],
                        "warmup_end": at_warm and at_warm["rss_mib"], "end": end["rss_mib"],
                        "max": max(f["rss_mib"] for _, f in rows),
                        "slope_per_10min": _round(slope(t_after,
                                                        [f["rss_mib"] for _, f in after]))},
            "fds": {"start": start["fds"], "warmup_end": at_warm and at_warm["fds"],
                    "end": end["fds"], "max": max(f["fds"] for _, f in rows),
                    "slope_per_10min": _round(slope(t_after, [f["fds"] for _, f in after]))},
            "threads": {"start": start["threads"], "warmup_end": at_warm and at_warm["threads"],
                        "end": end["threads"], "max": max(f["threads"] for _, f in rows)},
            "cpu_cores": round((end["cpu_s"] - start["cpu_s"]) / (rows[-1][0] - rows[0][0]), 3)
            if rows[-1][0] > rows[0][0] else None}


def verdict(proc: dict, settings: dict) -> str:
    """``flat`` when both slopes after the warm-up are within their bounds, ``grows``
    when either is above, ``unknown`` without enough samples after the warm-up."""
    rs, fs = proc.get("rss_mib", {}).get("slope_per_10min"), proc.get("fds", {}).get(
        "slope_per_10min")
    if rs is None or fs is None:
        return "unknown"
    ok = (rs <= settings["rss_slope_max_mib_per_10min"]
          and fs <= settings["fd_slope_max_per_10min"])
    return "flat" if ok else "grows"


def car_figures(streams: list[StreamCount], end: dict, samples: list[dict]) -> dict:
    from twin.sim.sledge_motion import LOOKAHEAD
    made = end["emulator"].get("samples")
    out = {}
    for st in streams:
        c = end["cars"].get(st.car)
        processed = None if c is None else c["samples"]
        not_processed = None if made is None or processed is None else made - processed
        behind = 0 if not_processed is None else max(0, not_processed - LOOKAHEAD)
        lost = st.lost + (twin_lost(c) if c else 1) + behind
        out[st.car] = {"emulator_samples": made, "twin_samples": processed,
                       "not_processed": not_processed, "twin_lookahead": LOOKAHEAD,
                       "stream": st.summary(), "twin": c, "lost": lost,
                       "lost_at_last_sample": samples[-1]["cars"][st.car]["lost"]
                       if samples else None}
    return out


def run(minutes: float, cars: int, settings: dict, use_browser: bool, progress) -> dict:
    started: list[Child] = []
    seconds = minutes * 60.0
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="twin-bench-soak-") as data_dir:
        try:
            system = start_system(cars, settings, data_dir, started)
            samples, streams, browser, api_errors = asyncio.run(
                soak(system, seconds, settings, use_browser, progress))
            end = drain(system, settings)
        finally:
            for child in reversed(started):
                child.stop()
    warmup_s = settings["warmup_s"]
    procs = {who: process_figures(samples, who, warmup_s) for who in ("server", "emulator")}
    verdicts = {who: verdict(p, settings) for who, p in procs.items()}
    per_car = car_figures(streams, end, samples)
    degraded = [s["t_s"] for s in samples if s["health"] != "ok"]
    reasons = Counter(r for s in samples for r in s["reasons"])
    bro = [s.get("browser") for s in samples if s.get("browser")]
    lost = sum(c["lost"] for c in per_car.values())
    em = end["emulator"]
    return {
        "setup": {"minutes": minutes, "cars": cars, "warmup_s": warmup_s,
                  "sample_s": settings["sample_s"], "stream_rate_hz": settings["stream_rate_hz"],
                  "browser": use_browser,
                  "bounds": {"rss_slope_max_mib_per_10min":
                             settings["rss_slope_max_mib_per_10min"],
                             "fd_slope_max_per_10min": settings["fd_slope_max_per_10min"]}},
        "verdict": "flat" if all(v == "flat" for v in verdicts.values()) else (
            "grows" if "grows" in verdicts.values() else "unknown"),
        "verdicts": verdicts, "lost": lost,
        "delivered": sum(c["stream"]["samples"] for c in per_car.values()),
        "processes": procs, "cars": per_car, "dashboard": browser,
        "health_degraded_samples": len(degraded), "health_degraded_at_s": degraded[:20],
        "health_reasons": dict(reasons.most_common(10)),
        "stale_s_max": max((s["stale_s_max"] for s in samples), default=None),
        "browser_processes": None if not bro else {
            "rss_mib_start": bro[0]["rss_mib"], "rss_mib_end": bro[-1]["rss_mib"],
            "cpu_cores": round((bro[-1]["cpu_s"] - bro[0]["cpu_s"])
                               / max(1e-9, samples[-1]["t_s"] - samples[0]["t_s"]), 3)},
        "emulator": {k: em.get(k) for k in ("samples", "blocks", "messages",
                                            "dropped_by_bridge", "behind_s_max",
                                            "late_batches", "wall_s", "cpu_s")},
        "server_errors": server_errors(system.server.err),
        "api_errors": {"count": len(api_errors), "first": api_errors[:10]},
        "server_log_warnings": [ln[:200] for ln in system.server.err
                                if "WARNING" in ln or "ERROR" in ln][:20],
        "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0],
                    "loadavg_start": [round(x, 2) for x in load0],
                    "loadavg_end": [round(x, 2) for x in os.getloadavg()]},
        "series": {"t_s": [s["t_s"] for s in samples],
                   "server_rss_mib": [_get(s, "server", "rss_mib") for s in samples],
                   "server_fds": [_get(s, "server", "fds") for s in samples],
                   "server_threads": [_get(s, "server", "threads") for s in samples],
                   "emulator_rss_mib": [_get(s, "emulator", "rss_mib") for s in samples],
                   "emulator_fds": [_get(s, "emulator", "fds") for s in samples],
                   "stale_s_max": [s["stale_s_max"] for s in samples],
                   "lost": [sum(c["lost"] for c in s["cars"].values()) for s in samples]},
    }


def _get(s: dict, who: str, key: str):
    return None if s[who] is None else s[who][key]


def _round(v: float | None, digits: int = 3) -> float | None:
    return None if v is None else round(v, digits)


# ---- the report ------------------------------------------------------------------------------

def format_report(r: dict) -> str:
    su = r["setup"]
    b = su["bounds"]
    lines = [f"twin serve soak: {su['cars']} cars at 1 kHz, {su['minutes']:g} min, "
             f"warm-up {su['warmup_s']:g} s, a sample every {su['sample_s']:g} s; streams at "
             f"{su['stream_rate_hz']:g} Hz per car"
             + (" and the dashboard in Chromium" if su["browser"] else " (no browser)")]
    for who, p in r["processes"].items():
        if not p.get("rss_mib"):
            lines.append(f"{who}: no samples")
            continue
        rs, fd, th = p["rss_mib"], p["fds"], p["threads"]
        lines.append(
            f"{who}: RSS {rs['start']:.1f} MiB at start, {_f(rs['warmup_end'])} at the end of "
            f"the warm-up, {rs['end']:.1f} at the end (max {rs['max']:.1f}), slope "
            f"{_f(rs['slope_per_10min'], 2)} MiB per 10 min; fds {fd['start']}, "
            f"{fd['warmup_end']}, {fd['end']} (max {fd['max']}), slope "
            f"{_f(fd['slope_per_10min'], 2)} per 10 min; threads {th['warmup_end']} -> "
            f"{th['end']}; {p['cpu_cores']} cores: {r['verdicts'][who]}")
    lines.append(f"  bounds: RSS {b['rss_slope_max_mib_per_10min']:g} MiB per 10 min, fds "
                 f"{b['fd_slope_max_per_10min']:g} per 10 min")
    lines.append(f"  {'car':16s} {'emulator':>9s} {'twin':>9s} {'stream':>9s} {'lost':>5s}")
    for car, c in r["cars"].items():
        lines.append(f"  {car:16s} {_i(c['emulator_samples'])} {_i(c['twin_samples'])} "
                     f"{_i(c['stream']['samples'])} {c['lost']:5d}"
                     + (f"  {c['stream']['error']}" if c["stream"]["error"] else ""))
    d = r["dashboard"]
    if d and d["stream"]:
        lines.append(f"  dashboard (Chromium, {d['stream']['car']}): "
                     f"{d['stream']['samples']} samples, holes {d['stream']['holes']}, "
                     f"dropped {d['stream']['dropped']}, console errors "
                     f"{len(d['console_errors'])}")
    if r["api_errors"]["count"]:
        lines.append(f"API errors of the bench's own requests: {r['api_errors']['count']} "
                     f"(first: {r['api_errors']['first'][0]})")
    lines.append(f"health degraded in {r['health_degraded_samples']} of "
                 f"{len(r['series']['t_s'])} samples; server tracebacks "
                 f"{r['server_errors']['tracebacks']}; load average "
                 f"{r['machine']['loadavg_start']} -> {r['machine']['loadavg_end']}")
    lines.append(f"verdict: {r['verdict']}, {r['lost']} samples lost, {r['delivered']} "
                 "delivered to the streams")
    return "\n".join(lines)


def _f(v, digits: int = 1) -> str:
    return "-" if v is None else f"{v:.{digits}f}"


def _i(v) -> str:
    return f"{'-':>9s}" if v is None else f"{v:9d}"


# ---- command line ----------------------------------------------------------------------------

def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--minutes", type=float, required=True, help="length of the soak")
    p.add_argument("--cars", type=int, default=None,
                   help="cars the emulator plays (default [soak_bench] cars)")
    p.add_argument("--warmup", type=float, default=None, metavar="S",
                   help="seconds left out of the slopes (default [live] buffer_s + "
                        "[soak_bench] warmup_after_buffer_s)")
    p.add_argument("--sample", type=float, default=None, metavar="S",
                   help="seconds between samples (default [soak_bench] sample_s)")
    p.add_argument("--no-browser", action="store_true",
                   help="WebSocket clients only, no Chromium on the dashboard")
    p.add_argument("--json", action="store_true", help="one JSON object instead of the text")


def report(args: argparse.Namespace) -> int:
    from twin.errors import InputError
    settings = bench_settings()
    if args.minutes <= 0:
        raise InputError("--minutes must be > 0")
    for name, key in (("warmup", "warmup_s"), ("sample", "sample_s")):
        value = getattr(args, name)
        if value is not None:
            if value < 0 or (key == "sample_s" and value == 0):
                raise InputError(f"--{name} must be > 0")
            settings[key] = value
    cars = args.cars if args.cars is not None else settings["cars"]
    if cars < 1:
        raise InputError("--cars must be >= 1")
    use_browser = settings["browser"] and not args.no_browser
    if use_browser and chromium_path(settings) is None:
        raise InputError(f"no Chromium at {os.environ.get('TWIN_CHROMIUM', settings['chromium'])}"
                         " (set TWIN_CHROMIUM, or --no-browser)")

    def progress(s: dict) -> None:
        srv = s["server"] or {}
        print(f"soak {s['t_s']:8.1f} s: server RSS {srv.get('rss_mib', 0):7.1f} MiB, fds "
              f"{srv.get('fds', '-')}, threads {srv.get('threads', '-')}; health "
              f"{s['health']}; lost {sum(c['lost'] for c in s['cars'].values())}",
              file=sys.stderr, flush=True)

    r = run(args.minutes, cars, settings, use_browser, progress)
    print(json.dumps(r) if args.json else format_report(r))
    return 0 if r["verdict"] == "flat" and r["lost"] == 0 else 1
