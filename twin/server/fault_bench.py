"""``twin bench faults``: faults injected into real processes, and what recovers.

Every process is a real ``python -m twin.cli ...`` on loopback (127.0.0.1, multicast
scouting off). Each case injects one fault, then measures what recovers, how long it
takes (wall seconds from the fault until data flow again or the API is healthy again)
and what was lost (counted from sequence numbers, batch times and the recording):

- ``emulator``: ``kill -9`` of the embedded emulator of a ``twin serve`` (peer mode, the
  emulator is the hub), killed early (``[fault_bench] emulator_kill_after_samples``):
  the supervisor restarts it; the time until ``/api/health`` is ``ok`` and the car's
  samples flow again; lost: the restarted emulator's batches that were published before
  the server found it again (the first sequence number the twin took from it); nothing
  the server had buffered is lost.
- ``live``: ``kill -9`` of a ``twin live`` worker (a client of a ``twin router``); a new
  one is started at once (as systemd would); the time until its outputs flow; lost: the
  output samples between the last batch of the killed worker and the first of the new
  one (from the batches' sensor times).
- ``record``: ``kill -9`` of ``twin record``: its file is read with the recovery of
  ``twin recording info``; every batch that reached the bench more than
  ``record_tail_bound_s`` before the kill must be in it, without a hole; lost: the
  batches at the tail (count and age at the kill).
- ``server``: ``kill -9`` of ``twin serve`` after a parameter version, a gap result and
  an identification run; started again on the same data directory and ports: the time
  until the API answers and until it is healthy; the version in force, the last gap
  result and the run must be back (lost: the items that are not).
- ``router``: ``kill -9`` of the ``twin router`` with the emulator, a live worker, a
  recorder and the bench as clients, started again on the same endpoint after
  ``router_down_s``: the time from its port accepting connections again until sensor
  data, twin outputs and the recording flow again (and from the kill, in the details);
  lost: sensor batches (sequence gaps) at the bench and in the recording; what was
  recorded before the fault is all there. The router is down longer than the live
  twin's aligner bridges (4.1 s), so the twin must start again on the data that resume.

The bench's own zenoh session (a client of the router, like the others) sees what
flows: it reads the header, the arrival time and the publisher's source id
(:func:`twin.bus.stream.source_of`) of every batch. Settings: ``[fault_bench]`` in
``config/server.toml``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import secrets
import signal
import statistics
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from twin.bus.keys import OUTPUT_PATH
from twin.procs import Child, free_port, wait_for
from twin.server.stop_bench import alive, emulator_pid, port_open

CAR = "rottweil/car1"
SENSOR_BASE = f"multi/{CAR}"
TWIN_BASE = f"twin/{CAR}"
CABIN = f"{SENSOR_BASE}/imu/cabin"
OUTPUT = f"{TWIN_BASE}/{OUTPUT_PATH}"
SENSOR_KEYS = [CABIN, f"{SENSOR_BASE}/imu/sledge", f"{SENSOR_BASE}/actuator/1/state",
               f"{SENSOR_BASE}/actuator/2/state", f"{SENSOR_BASE}/travel"]
CASES = ("emulator", "live", "record", "server", "router")
D_KEY = "bearing.d_Nms_per_rad"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES),
                   help="the cases to run (default: all)")
    p.add_argument("--repeats", type=int, default=1,
                   help="runs of every case; the table shows the median (default 1)")
    p.add_argument("--json", action="store_true")


def bench_settings() -> dict:
    from twin.server.config import load_config
    return load_config(None)["fault_bench"]


@dataclass
class CaseResult:
    """One case's outcome. ``recovery_s``: wall seconds from the fault to the first sign
    named in ``recovers`` (None: it did not recover within the case's timeout); ``lost``:
    counts of what did not arrive or was not kept; ``kept``: whether nothing already
    recorded (buffered, stored) was lost."""

    case: str
    recovers: str
    recovery_s: float | None
    lost: dict
    kept: bool
    details: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"case": self.case, "recovers": self.recovers, "recovery_s": self.recovery_s,
                "lost": self.lost, "kept": self.kept, "details": self.details}


# ---- what flows: the bench's own zenoh session --------------------------------------------

@dataclass(frozen=True)
class Seen:
    """A batch the bench received: arrival (time.monotonic), header fields, source id."""

    at: float
    seq: int
    t0_ns: int
    n: int
    dt_ns: int
    source: bytes | None

    @property
    def t_end_ns(self) -> int:
        return self.t0_ns + self.n * self.dt_ns


class Observer:
    """Subscribes to ``multi/**`` and ``twin/**`` as a client of the bus in ``bus_path``;
    keeps the header of every wire batch per key."""

    def __init__(self, bus_path: Path):
        from twin.bus.session import load_bus_config, open_session
        self.session = open_session(load_bus_config(bus_path), is_hub=False)
        self.seen: dict[str, list[Seen]] = {}
        self.lock = threading.Lock()
        self.subs = [self.session.declare_subscriber(k, self._on) for k in
                     ("multi/**", "twin/**")]

    def _on(self, sample) -> None:
        from twin.bus import wire
        from twin.bus.stream import source_of
        at = time.monotonic()
        raw = sample.payload.to_bytes()
        head = wire.peek(raw)
        if head is None:
            return  # the twin's health (JSON), an abort
        item = Seen(at, head.seq, head.t0_ns, head.n, head.dt_ns, source_of(sample))
        with self.lock:
            self.seen.setdefault(str(sample.key_expr), []).append(item)

    def items(self, key: str) -> list[Seen]:
        with self.lock:
            return list(self.seen.get(key, ()))

    def first_after(self, key: str, t: float, new_source_than: bytes | None = None
                    ) -> Seen | None:
        """The first batch of ``key`` that arrived after ``t`` (from another source than
        ``new_source_than``, when given)."""
        for s in self.items(key):
            if s.at > t and (new_source_than is None or s.source != new_source_than):
                return s
        return None

    def close(self) -> None:
        with contextlib.suppress(Exception):
            for s in self.subs:
                s.undeclare()
            self.session.close()


def seq_lost(items: list[Seen]) -> int:
    """Batches missing between consecutive batches of one source (a new source is a
    restarted publisher, no loss: :func:`twin.bus.stream.seq_gap`)."""
    from twin.bus.stream import seq_gap
    lost = 0
    for a, b in zip(items, items[1:], strict=False):
        lost += seq_gap(a.seq, b.seq, a.source, b.source) or 0
    return lost


# ---- the router cluster: router, emulator, live worker, recorder, bench ---------------------

def write_bus_file(path: Path, endpoint: str) -> Path:
    path.write_text('schema = "multi-twin.bus.v1"\n[session]\nmode = "client"\n'
                    f'hub = "{endpoint}"\nmulticast_scouting = false\n')
    return path


class Cluster:
    """A ``twin router`` on a free loopback port and clients of it: the emulator (one car,
    standstill), a ``twin live`` worker, a recorder, and the bench's :class:`Observer`."""

    def __init__(self, tmp: Path, settings: dict):
        self.tmp, self.s = tmp, settings
        self.port = free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.port}"
        self.bus = write_bus_file(tmp / "bus.toml", self.endpoint)
        self.children: list[Child] = []
        self.router = self.start_router()
        self.observer = Observer(self.bus)
        self.emulator = self._start("twin emulate", [
            "emulate", "--bus", self.bus, "--join", "--scenario", "standstill",
            "--speed", settings["emulator_speed"]], "twin emulate:")
        self.live = self.start_live()
        self.recorder: Child | None = None
        self.recordings = 0

    def _start(self, name: str, args: list, ready: str) -> Child:
        child = Child.twin(name, [str(a) for a in args])
        self.children.append(child)
        child.wait_line(ready, self.s["ready_timeout_s"])
        return child

    def start_router(self) -> Child:
        return self._start("twin router", ["router", "--listen", self.endpoint],
                           "twin router:")

    def start_live(self) -> Child:
        return self._start("twin live", ["live", "--bus", self.bus], "twin live:")

    def start_recorder(self, keys: list[str]) -> tuple[Child, Path]:
        self.recordings += 1
        out = self.tmp / f"rec{self.recordings}.mcap"
        child = self._start("twin record", ["record", out, "--bus", self.bus, "--json",
                                            "--keys", *keys], "recording")
        self.recorder = child
        return child, out

    def flowing(self, key: str, since: float, timeout_s: float | None = None,
                new_source_than: bytes | None = None) -> Seen:
        """The first batch of ``key`` after ``since``; RuntimeError if none comes."""
        return wait_for(lambda: self.observer.first_after(key, since, new_source_than),
                        timeout_s or self.s["flow_timeout_s"], f"{key} after the fault",
                        poll_s=0.02)

    def close(self) -> None:
        self.observer.close()
        for c in reversed(self.children):
            c.stop()


def kill9(child: Child) -> float:
    """SIGKILL, reaped; the monotonic time it was sent."""
    t = time.monotonic()
    child.proc.send_signal(signal.SIGKILL)
    child.proc.wait(timeout=10)
    return t


def case_live(cl: Cluster) -> CaseResult:
    """``kill -9`` of the ``twin live`` worker, a new one started at once."""
    s = cl.s
    cl.flowing(OUTPUT, time.monotonic() - s["flow_before_kill_s"])
    time.sleep(s["flow_before_kill_s"])
    t_kill = kill9(cl.live)
    old = cl.observer.items(OUTPUT)
    last_old = old[-1]
    cl.live = cl.start_live()
    t_started = time.monotonic()
    first_new = cl.flowing(OUTPUT, t_kill, new_source_than=last_old.source)
    time.sleep(s["flow_after_s"])
    items = cl.observer.items(OUTPUT)
    new = [x for x in items if x.source == first_new.source]
    lost_samples = max(0, round((first_new.t0_ns - last_old.t_end_ns) / first_new.dt_ns))
    return CaseResult(
        "live", "twin outputs on twin/... from the new worker",
        first_new.at - t_kill,
        {"output_samples": lost_samples,
         "output_s": round(lost_samples * first_new.dt_ns * 1e-9, 3),
         "output_batches_in_sequence": seq_lost(old) + seq_lost(new)},
        kept=len(new) > 1 and seq_lost(new) == 0,
        details={"restart_spawn_to_ready_s": round(t_started - t_kill, 3),
                 "old_worker_batches": len(old), "new_worker_batches": len(new)})


def case_record(cl: Cluster) -> CaseResult:
    """``kill -9`` of ``twin record``; its file read with recovery."""
    from twin.record.mcap_io import read_recording
    s = cl.s
    rec, out = cl.start_recorder(["multi/**"])
    t_rec = time.monotonic()
    time.sleep(s["record_before_kill_s"])
    t_kill = kill9(rec)
    t_read = time.monotonic()
    recording = read_recording(out)
    read_s = time.monotonic() - t_read
    bound = s["record_tail_bound_s"]
    in_file: dict[str, set] = {}
    for m in recording.messages:
        if m.batch is not None:  # (seq, sensor time of the first sample), as observed
            in_file.setdefault(m.key, set()).add((m.batch.seq, m.batch.t0_ns))
    tail_batches, tail_age, holes, late_missing = 0, 0.0, 0, 0
    for key in SENSOR_KEYS:
        got = in_file.get(key, set())
        seen = [x for x in cl.observer.items(key) if t_rec < x.at < t_kill]
        recorded_idx = [i for i, x in enumerate(seen) if (x.seq, x.t0_ns) in got]
        if not recorded_idx:
            late_missing += len(seen)
            continue
        first, last = recorded_idx[0], recorded_idx[-1]
        # a hole: a batch between two recorded ones that is not in the file
        holes += (last - first + 1) - len(recorded_idx)
        tail = seen[last + 1:]
        tail_batches += len(tail)
        if tail:
            tail_age = max(tail_age, t_kill - tail[0].at)
        late_missing += sum(1 for x in tail if t_kill - x.at > bound)
    return CaseResult(
        "record", "the file up to the kill (s: to read it with recovery)", round(read_s, 3),
        {"tail_batches": tail_batches, "tail_s": round(tail_age, 3),
         "older_than_bound": late_missing, "holes": holes},
        kept=holes == 0 and late_missing == 0 and len(recording.messages) > 0,
        details={"recovered": recording.recovered, "lost_bytes": recording.lost_bytes,
                 "torn_messages": recording.torn_messages,
                 "messages": len(recording.messages), "tail_bound_s": bound,
                 "recovery_s_is": "the time to read the file"})


def case_router(cl: Cluster) -> CaseResult:
    """``kill -9`` of the router, started again on the same endpoint after
    ``router_down_s``; every client reconnects on its own."""
    from twin.record.mcap_io import read_recording
    s = cl.s
    rec, out = cl.start_recorder(["multi/**", "twin/**"])
    # the recorder and the (new) live worker have data before the fault
    cl.flowing(CABIN, time.monotonic())
    cl.flowing(OUTPUT, time.monotonic())
    time.sleep(s["flow_before_kill_s"])
    t_kill = kill9(cl.router)
    before = {k: cl.observer.items(k) for k in (*SENSOR_KEYS, OUTPUT)}
    time.sleep(s["router_down_s"])
    t_spawn = time.monotonic()
    cl.router = Child.twin("twin router", ["router", "--listen", cl.endpoint])
    cl.children.append(cl.router)
    # up: its port accepts connections (the clients may be linked before it says so)
    wait_for(lambda: port_open(cl.port), s["ready_timeout_s"], "the router's port",
             poll_s=0.01)
    t_up, t_up_wall = time.monotonic(), time.time_ns()
    cl.router.wait_line("twin router:", s["ready_timeout_s"])
    t_line = time.monotonic()
    sensor = cl.flowing(CABIN, t_up)
    outputs = cl.flowing(OUTPUT, t_up)
    time.sleep(s["flow_after_s"])
    rec.interrupt_and_wait(s["ready_timeout_s"])
    cl.recorder = None
    recording = read_recording(out)
    after_wall = [m for m in recording.messages if m.publish_time_ns > t_up_wall]
    rec_first_ns = min((m.publish_time_ns for m in after_wall), default=None)
    lost_bench = sum(seq_lost(cl.observer.items(k)) for k in SENSOR_KEYS)
    by_key: dict[str, list] = {}
    for m in recording.messages:
        by_key.setdefault(m.key, []).append(m)
    lost_rec = 0
    kept = True
    for key in SENSOR_KEYS:
        msgs = by_key.get(key, [])
        lost_rec += sum((b.sequence - a.sequence - 1) % (1 << 32) for a, b in
                        zip(msgs, msgs[1:], strict=False) if b.sequence != a.sequence + 1)
        # what the bench saw before the fault, from the recorder's start on, is recorded
        recorded = {(m.batch.seq, m.batch.t0_ns) for m in msgs}
        first = min(recorded, default=None)
        kept &= first is not None and all(
            (x.seq, x.t0_ns) in recorded for x in before[key]
            if (x.seq, x.t0_ns) >= first and x.at < t_kill - s["record_tail_bound_s"])
    pred = cl.observer.items(OUTPUT)
    gap_samples = sum(round((b.t0_ns - a.t_end_ns) / b.dt_ns) for a, b in
                      zip(pred, pred[1:], strict=False)
                      if a.source == b.source and b.t0_ns > a.t_end_ns)
    cabin = cl.observer.items(CABIN)
    sensor_s = sum(b.t0_ns - a.t_end_ns for a, b in zip(cabin, cabin[1:], strict=False)
                   if a.source == b.source and b.t0_ns > a.t_end_ns) * 1e-9
    recording_s = None if rec_first_ns is None else (rec_first_ns - t_up_wall) * 1e-9
    recovery = max(sensor.at - t_up, outputs.at - t_up,
                   recording_s if recording_s is not None else 0.0)
    return CaseResult(
        "router", "sensor data, twin outputs, the recording: from the new router's port open",
        recovery,
        {"sensor_batches_bench": lost_bench, "sensor_batches_recording": lost_rec,
         "sensor_s": round(sensor_s, 3), "output_samples": gap_samples},
        kept=kept and rec_first_ns is not None,
        details={"router_down_s": s["router_down_s"],
                 "sensor_after_router_up_s": round(sensor.at - t_up, 3),
                 "outputs_after_router_up_s": round(outputs.at - t_up, 3),
                 "recording_after_router_up_s": None if recording_s is None else
                 round(recording_s, 3),
                 "kill_to_router_up_s": round(t_up - t_kill, 3),
                 "router_spawn_to_port_open_s": round(t_up - t_spawn, 3),
                 "router_port_open_to_ready_line_s": round(t_line - t_up, 3),
                 "kill_to_data_s": round(max(sensor.at, outputs.at) - t_kill, 3)})


def run_cluster_cases(cases: list[str], settings: dict) -> list[CaseResult]:
    """``live``, ``record`` and ``router`` on one cluster, in this order."""
    out = []
    with tempfile.TemporaryDirectory(prefix="twin-bench-faults-") as tmp:
        cl = Cluster(Path(tmp), settings)
        try:
            for name, fn in (("live", case_live), ("record", case_record),
                             ("router", case_router)):
                if name in cases:
                    try:
                        out.append(fn(cl))
                    except RuntimeError as exc:  # did not recover: the logs say why
                        out.append(CaseResult(name, "did not recover", None, {}, False, {
                            "error": str(exc), "logs": {
                                c.name: c.stderr_tail(15) for c in cl.children}}))
                        break
        finally:
            cl.close()
    return out


# ---- twin serve: its emulator killed, itself killed ----------------------------------------

class Server:
    """A ``twin serve`` on free loopback ports (the embedded emulator on a private hub)."""

    def __init__(self, data_dir: Path, settings: dict, speed: float, ports=None):
        self.s = settings
        self.data_dir = data_dir
        self.speed = speed
        self.port, self.hub_port = ports or (free_port(), free_port())
        self.token = secrets.token_hex(8)
        self.child: Child | None = None
        self.client = None

    def start(self) -> float:
        """Spawn; the monotonic time of the spawn (ready is not waited for)."""
        import httpx
        t = time.monotonic()
        self.child = Child.twin("twin serve", [
            "serve", "--port", str(self.port), "--no-viser",
            "--hub", f"tcp/127.0.0.1:{self.hub_port}", "--data-dir", str(self.data_dir),
            "--token", self.token, "--scenario", "standstill",
            "--emulator-speed", str(self.speed)])
        self.client = httpx.Client(base_url=f"http://127.0.0.1:{self.port}", timeout=30.0,
                                   headers={"Authorization": f"Bearer {self.token}"})
        return t

    def ready(self) -> None:
        self.child.wait_line("dashboard:", self.s["ready_timeout_s"])

    def answers(self) -> dict | None:
        import httpx
        try:
            r = self.client.get("/api/health", timeout=1.0)
        except httpx.HTTPError:
            return None
        return r.json() if r.status_code == 200 else None

    def car(self) -> dict | None:
        return next((c for c in self.client.get("/api/cars").json() if c["car"] == CAR),
                    None)

    def samples(self) -> int:
        c = self.car()
        return c["samples_buffered"] if c else 0

    def wait_samples(self, n: int) -> int:
        return wait_for(lambda: (k := self.samples()) >= n and k, self.s["flow_timeout_s"],
                        f"{n} samples of {CAR}", poll_s=0.1)

    def close(self) -> None:
        if self.client is not None:
            self.client.close()
        if self.child is not None:
            self.child.stop()


def case_emulator(settings: dict) -> CaseResult:
    """``kill -9`` of the embedded emulator soon after its start."""
    s = settings
    with tempfile.TemporaryDirectory(prefix="twin-bench-faults-srv-") as tmp:
        srv = Server(Path(tmp) / "data", s, s["emulator_speed"])
        srv.start()
        try:
            srv.ready()
            srv.wait_samples(s["emulator_kill_after_samples"])
            pid = wait_for(lambda: emulator_pid(srv.child.proc.pid), 10, "the emulator")
            t_kill = time.monotonic()
            os.kill(pid, signal.SIGKILL)
            before = srv.samples()
            h = wait_for(lambda: (x := srv.answers()) and x["status"] == "degraded" and x,
                         s["flow_timeout_s"], "degraded after the kill", poll_s=0.05)
            t_degraded = time.monotonic() - t_kill
            last: dict = {}

            def healthy():
                last.update(srv.answers() or {})
                c = srv.car()
                return last.get("status") == "ok" and c and c["stale_s"] < 1.0 and \
                    c["samples_buffered"] > before and c
            try:
                wait_for(healthy, s["emulator_recovery_max_s"], "health ok, samples flowing",
                         poll_s=0.05)
                t_ok = time.monotonic() - t_kill
            except RuntimeError:
                t_ok = None
            after = srv.samples()
            first = None
            m = None
            for line in srv.child.err:
                # the first of the car's streams to arrive (the twin starts again on it,
                # the others follow on fresh guards); all five are published together
                m = re.search(r"comes from a publisher that started again "
                              r"\(its batch (\d+)", line)
                if m:
                    first = int(m.group(1))
                    break
            car = srv.car() or {}
            health = car.get("health", {})
        finally:
            srv.close()
    return CaseResult(
        "emulator", "the embedded emulator (restarted), /api/health ok, samples flowing",
        t_ok,
        {"restarted_emulator_batches": first,
         "twin_missing_batches": sum(health.get("missing_batches", {}).values())},
        kept=t_ok is not None and after >= before,
        details={"degraded_after_s": round(t_degraded, 3),
                 "degraded_reasons": h.get("reasons"), "last_reasons": last.get("reasons"),
                 "samples_before_kill": before, "samples_after": after,
                 "killed_after_samples": s["emulator_kill_after_samples"],
                 "emulator_restarts": last.get("emulator_restarts")})


def case_server(settings: dict) -> CaseResult:
    """``kill -9`` of ``twin serve``, started again on the same data directory."""
    s = settings
    with tempfile.TemporaryDirectory(prefix="twin-bench-faults-srv-") as tmp:
        data = Path(tmp) / "data"
        srv = Server(data, s, s["server_emulator_speed"])
        srv.start()
        srv2 = None
        try:
            srv.ready()
            srv.wait_samples(s["server_samples_before_gap"])
            r = srv.client.post("/api/gap", json={"live": {
                "car": CAR, "window_s": s["server_gap_window_s"]}}, timeout=120.0)
            if r.status_code != 200:
                raise RuntimeError(f"gap refused: {r.status_code} {r.text}")
            gap = r.json()
            r = srv.client.post("/api/ident/runs", json={
                "car": CAR, "actuator": "1", "frequencies_hz": s["server_run_hz"]})
            if r.status_code != 202:
                raise RuntimeError(f"run refused: {r.status_code} {r.text}")
            run_id = r.json()["id"]
            run = wait_for(lambda: (x := srv.client.get(f"/api/ident/runs/{run_id}").json())
                           ["status"] in ("done", "failed", "aborted") and x,
                           s["server_run_timeout_s"], "the identification run", poll_s=0.25)
            r = srv.client.put("/api/params", json={"values": {D_KEY: [
                v * 1.01 for v in _damping()]}, "note": "twin bench faults"})
            if r.status_code != 201:
                raise RuntimeError(f"PUT /api/params: {r.status_code} {r.text}")
            version = srv.client.get("/api/params").json()["version"]
            t_kill = kill9(srv.child)
            gone = wait_for(lambda: not port_open(srv.port) and
                            not any(alive(p) for p in _emulators_of_dead(srv)), 10,
                            "the killed server's ports and emulator gone", poll_s=0.05)
            srv2 = Server(data, s, s["server_emulator_speed"], (srv.port, srv.hub_port))
            t_spawn = srv2.start()
            first = wait_for(srv2.answers, s["server_recovery_max_s"], "the API answers",
                             poll_s=0.05)
            t_api = time.monotonic()
            try:
                wait_for(lambda: (x := srv2.answers()) and x["status"] == "ok",
                         s["server_recovery_max_s"], "health ok", poll_s=0.1)
                t_ok = time.monotonic() - t_kill
            except RuntimeError:
                t_ok = None
            now_version = srv2.client.get("/api/params").json()["version"]
            gap_last = srv2.client.get("/api/gap/last")
            run_after = srv2.client.get(f"/api/ident/runs/{run_id}")
            lost = {"params_version": int(now_version != version),
                    "gap_result": int(gap_last.status_code != 200 or gap_last.json() != gap),
                    "ident_runs": int(run_after.status_code != 200 or
                                      run_after.json()["status"] != run["status"])}
        finally:
            srv.close()
            if srv2 is not None:
                srv2.close()
    return CaseResult(
        "server", "the API on the same data directory: version in force, gap result, runs",
        t_api - t_kill,
        lost, kept=not any(lost.values()),
        details={"spawn_to_api_s": round(t_api - t_spawn, 3),
                 "kill_to_health_ok_s": None if t_ok is None else round(t_ok, 3),
                 "first_health": first.get("status"), "version": version,
                 "run_status": run["status"], "old_parts_gone": bool(gone)})


def _damping() -> list[float]:

    from twin import params as params_mod
    return list(params_mod.load().values[D_KEY])


def _emulators_of_dead(srv: Server) -> list[int]:
    """Emulator processes still around after their server was killed (the embedded
    emulator dies with its parent: PR_SET_PDEATHSIG)."""
    out = []
    with contextlib.suppress(OSError):
        for d in Path("/proc").iterdir():
            if not d.name.isdigit():
                continue
            with contextlib.suppress(OSError):
                cmd = (d / "cmdline").read_bytes()
                if b"emulate" in cmd and f"127.0.0.1:{srv.hub_port}".encode() in cmd:
                    out.append(int(d.name))
    return out


# ---- the command -----------------------------------------------------------------------------

def run_cases(cases: list[str], settings: dict) -> list[CaseResult]:
    results = []
    if "emulator" in cases:
        results.append(_or_failed("emulator", case_emulator, settings))
    cluster = [c for c in cases if c in ("live", "record", "router")]
    if cluster:
        results += run_cluster_cases(cluster, settings)
    if "server" in cases:
        results.append(_or_failed("server", case_server, settings))
    return results


def _or_failed(name: str, fn, settings: dict) -> CaseResult:
    try:
        return fn(settings)
    except RuntimeError as exc:  # a step before the measurement did not happen in time
        return CaseResult(name, "did not recover", None, {}, False, {"error": str(exc)})


def _median_counts(losts: list[dict]) -> dict:
    """Per key, the median over the runs of what was lost (None where a run has none)."""
    keys = [k for k in losts[0]] if losts else []
    out = {}
    for k in keys:
        vals = [x.get(k) for x in losts]
        out[k] = statistics.median(vals) if all(v is not None for v in vals) else None
    return out


def lost_text(r: dict) -> str:
    return ", ".join(f"{k} {'-' if v is None else f'{v:g}'}" for k, v in r["lost"].items())


def report(args: argparse.Namespace) -> int:
    from twin.errors import InputError
    if args.repeats < 1:
        raise InputError("--repeats must be >= 1")
    settings = bench_settings()
    runs: dict[str, list[dict]] = {}
    for _ in range(args.repeats):
        for r in run_cases(args.cases, settings):
            runs.setdefault(r.case, []).append(r.as_dict())
    rows = []
    for case in args.cases:
        rs = runs.get(case, [])
        times = [r["recovery_s"] for r in rs if r["recovery_s"] is not None]
        rows.append({"case": case, "recovers": rs[0]["recovers"],
                     "recovery_s": statistics.median(times) if len(times) == len(rs)
                     else None,
                     "recovery_max_s": max(times) if len(times) == len(rs) else None,
                     "lost": _median_counts([r["lost"] for r in rs]),
                     "kept": all(r["kept"] for r in rs),
                     "runs": rs})
    ok = all(r["kept"] and r["recovery_s"] is not None for r in rows)
    if args.json:
        print(json.dumps({"repeats": args.repeats, "cases": rows, "ok": ok}))
        return 0 if ok else 1
    print(f"{'case':9} {'what recovers':76} {'recovery s':>10} {'max s':>6}  lost"
          + (f" (median of {args.repeats})" if args.repeats > 1 else ""))
    for r in rows:
        rec = "-" if r["recovery_s"] is None else f"{r['recovery_s']:.2f}"
        top = "-" if r["recovery_max_s"] is None else f"{r['recovery_max_s']:.2f}"
        print(f"{r['case']:9} {r['recovers'][:76]:76} {rec:>10} {top:>6}  {lost_text(r)}"
              f"{'' if r['kept'] else '  (NOT KEPT)'}")
    return 0 if ok else 1
