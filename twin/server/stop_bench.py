"""``twin bench stop``: how long ``twin serve`` takes to stop after a stretch of mixed use.

Each repeat starts a real ``twin serve`` (the embedded emulator on a private loopback
hub, the 3D view on, a fresh data directory), then works it as a user would, all at
once at the moment of the stop:

- ``kill -9`` of the embedded emulator, and the wait until the supervisor's new one
  delivers data (health ``ok`` again);
- a live identification run on the car, running (commanding the tower) at the stop;
- an upload of a recording (a CSV of the emulator's plant);
- ``[stop_bench] ws_clients`` WebSocket clients of ``/api/stream`` at 1 kHz that never
  read (raw sockets with a small receive buffer), waited for until the server's socket
  buffers to them are full (about 30 s): the close it sends on stop cannot get out and
  is never answered; before issue 14 such a server waited for them for ever;

then SIGTERM. Figures per stop: the wall time until the process has ended, until its
HTTP and 3D-view ports refuse connections and until every emulator process it started
(the killed one's successor included) is gone; ``stop_s`` is the largest of them.
"""

from __future__ import annotations

import argparse
import base64
import contextlib
import json
import os
import secrets
import signal
import socket
import statistics
import tempfile
import time
from pathlib import Path

from twin.procs import Child, free_port, wait_for

CAR = "rottweil/car1"


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--repeats", type=int, default=20, help="stops measured (default 20)")
    p.add_argument("--json", action="store_true")


def bench_settings() -> dict:
    from twin.server.config import load_config
    return load_config(None)["stop_bench"]


# ---- the server's processes -----------------------------------------------------------------

def children(pid: int) -> list[int]:
    """The child processes of ``pid`` (every thread's, Linux /proc)."""
    out = []
    with contextlib.suppress(OSError):
        for task in Path(f"/proc/{pid}/task").iterdir():
            with contextlib.suppress(OSError):
                out += [int(p) for p in (task / "children").read_text().split()]
    return out


def emulator_pid(server_pid: int) -> int | None:
    for pid in children(server_pid):
        try:
            cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"emulate" in cmd:
            return pid
    return None


def alive(pid: int) -> bool:
    """Running, not a zombie (a zombie has ended: only its exit status is left)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def port_open(port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex(("127.0.0.1", port)) == 0


# ---- the use ---------------------------------------------------------------------------------

def silent_stream_client(port: int, car: str, rcvbuf_bytes: int,
                         rate_hz: float) -> socket.socket:
    """A WebSocket client of ``/api/stream`` that completes the handshake and never reads
    again (a browser tab frozen in the background; the sync clients of the websockets
    library read on a thread of their own, so it is a raw socket)."""
    s = socket.socket()
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, rcvbuf_bytes)
    s.settimeout(10.0)
    s.connect(("127.0.0.1", port))
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall((f"GET /api/stream?car={car}&rate_hz={rate_hz:g} HTTP/1.1\r\n"
               f"Host: 127.0.0.1:{port}\r\n"
               "Upgrade: websocket\r\nConnection: Upgrade\r\n"
               f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n\r\n").encode())
    head = b""
    while b"\r\n\r\n" not in head:
        chunk = s.recv(1)
        if not chunk:
            raise RuntimeError("the stream closed during the handshake")
        head += chunk
    if not head.startswith(b"HTTP/1.1 101"):
        raise RuntimeError(f"stream refused: {head[:80]!r}")
    return s


def send_queues(port: int) -> list[int]:
    """Bytes the server's established connections on ``port`` have not got out
    (tx_queue of /proc/net/tcp, loopback IPv4)."""
    out = []
    with contextlib.suppress(OSError):
        for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
            f = line.split()
            if f[3] == "01" and int(f[1].split(":")[1], 16) == port:
                out.append(int(f[4].split(":")[0], 16))
    return out


def backed_up(port: int, clients: int, settle_s: float, timeout_s: float) -> list[int]:
    """Wait until the server's sends to ``clients`` streams have stopped growing (its
    socket buffers are full: what the server writes now stays in its own process, and
    the close it sends on stop cannot get out); the queues then."""
    deadline = time.monotonic() + timeout_s
    last = send_queues(port)
    while time.monotonic() < deadline:
        time.sleep(settle_s)
        now = send_queues(port)
        if len(now) >= clients and sorted(now) == sorted(last):
            return now
        last = now
    raise RuntimeError(f"the streams' send queues still grow after {timeout_s} s: {last}")


def mixed_use(base_url: str, port: int, token: str, server_pid: int, recording: Path,
              settings: dict, back_up: bool) -> dict:
    """Open ``[stop_bench] ws_clients`` silent streams, kill -9 the emulator (and wait
    for its successor's data; with ``back_up`` until the server cannot send the streams
    more), upload ``recording``, start a live identification run; what is left
    open (the sockets) is returned for the stop."""
    import httpx
    client = httpx.Client(base_url=base_url, timeout=30.0,
                          headers={"Authorization": f"Bearer {token}"})

    def car_live() -> bool:
        entry = next((c for c in client.get("/api/cars").json() if c["car"] == CAR), None)
        return entry is not None and entry["stale_s"] < 1.0

    wait_for(car_live, 60, f"data of {CAR}", poll_s=0.2)
    # open early: their buffers fill while the emulator runs
    sockets = [silent_stream_client(port, CAR, settings["ws_rcvbuf_bytes"],
                                    settings["ws_rate_hz"])
               for _ in range(settings["ws_clients"])]
    # an emulator killed sooner is not recognised when the restarted one is found
    # again: its sequence numbers have gone past the dead one's (config/server.toml [stop_bench])
    need = settings["kill_after_samples"]
    wait_for(lambda: next((c["samples_buffered"] for c in client.get("/api/cars").json()
                           if c["car"] == CAR), 0) >= need, 60,
             f"{need} samples of {CAR}", poll_s=0.2)
    killed = wait_for(lambda: emulator_pid(server_pid), 10, "the emulator's process")
    os.kill(killed, signal.SIGKILL)
    successor = wait_for(lambda: (p := emulator_pid(server_pid)) not in (None, killed) and p,
                         30, "the emulator restarted")
    health: dict = {}

    def healthy() -> bool:
        health.update(client.get("/api/health").json())
        return health["status"] == "ok"

    try:
        wait_for(healthy, 60, "health ok after the emulator's restart", poll_s=0.2)
    except RuntimeError as exc:
        raise RuntimeError(f"{exc}: {health.get('reasons')}") from None
    wait_for(car_live, 60, f"data of {CAR} from the restarted emulator", poll_s=0.2)
    queues = backed_up(port, len(sockets), settings["back_up_settle_s"],
                       settings["back_up_timeout_s"]) if back_up else send_queues(port)
    with recording.open("rb") as f:
        r = client.post("/api/recordings", files={"file": (recording.name, f, "text/csv")})
    if r.status_code != 201:
        raise RuntimeError(f"upload refused: {r.status_code} {r.text}")
    r = client.post("/api/ident/runs", json={
        "car": CAR, "actuator": "1", "frequencies_hz": [5.0, 5.5, 6.0, 6.5, 7.0],
        "amplitude_N": 200.0, "source": "live"})
    if r.status_code != 202:
        raise RuntimeError(f"identification run refused: {r.status_code} {r.text}")
    run_id = r.json()["id"]
    wait_for(lambda: client.get(f"/api/ident/runs/{run_id}").json()["status"] == "running",
             30, "the identification run running", poll_s=0.2)
    client.close()
    return {"sockets": sockets, "emulators": [killed, successor], "run_id": run_id,
            "send_queues": queues}


def stop_and_time(proc, ports: list[int], emulators: list[int], limit_s: float,
                  sig: int = signal.SIGTERM) -> dict:
    """Send ``sig``; until ``limit_s``, when each part has gone (None: still there)."""
    t0 = time.monotonic()
    proc.send_signal(sig)
    gone: dict[str, float | None] = {"exit": None, "http": None, "viser": None,
                                     "emulator": None}
    while time.monotonic() - t0 < limit_s and None in gone.values():
        now = time.monotonic() - t0
        if gone["exit"] is None and proc.poll() is not None:
            gone["exit"] = now
        if gone["http"] is None and not port_open(ports[0]):
            gone["http"] = now
        if gone["viser"] is None and not port_open(ports[1]):
            gone["viser"] = now
        if gone["emulator"] is None and not any(alive(p) for p in emulators):
            gone["emulator"] = now
        time.sleep(0.02)
    done = None not in gone.values()
    return {**{f"{k}_s": v for k, v in gone.items()},
            "stop_s": max(gone.values()) if done else None, "code": proc.poll()}


# ---- the command -----------------------------------------------------------------------------

def one_stop(recording: Path, settings: dict) -> dict:
    token = secrets.token_hex(8)
    port, viser_port, hub_port = free_port(), free_port(), free_port()
    with tempfile.TemporaryDirectory(prefix="twin-bench-stop-") as data_dir:
        srv = Child.twin("twin serve", [
            "serve", "--port", str(port), "--viser-port", str(viser_port),
            "--hub", f"tcp/127.0.0.1:{hub_port}", "--data-dir", data_dir, "--token", token,
            "--scenario", "standstill", "--emulator-speed", str(settings["emulator_speed"])])
        sockets = []
        try:
            srv.wait_line("dashboard:", settings["ready_timeout_s"])
            use = mixed_use(f"http://127.0.0.1:{port}", port, token, srv.proc.pid, recording,
                            settings, back_up=True)
            sockets = use["sockets"]
            figures = stop_and_time(srv.proc, [port, viser_port], use["emulators"],
                                    settings["watch_s"])
            figures["send_queues"] = use["send_queues"]
        finally:
            for s in sockets:
                s.close()
            srv.stop()
        figures["stop_lines"] = [ln for ln in srv.err if "stop" in ln]
    return figures


def report(args: argparse.Namespace) -> int:
    from twin.errors import InputError
    if args.repeats < 1:
        raise InputError("--repeats must be >= 1")
    settings = bench_settings()
    with tempfile.TemporaryDirectory(prefix="twin-bench-stop-rec-") as tmp:
        recording = scenario_csv(Path(tmp) / "upload.csv", settings["upload_s"])
        stops = []
        for k in range(args.repeats):
            f = one_stop(recording, settings)
            stops.append(f)
            if not args.json:
                shown = "did not end" if f["stop_s"] is None else f"{f['stop_s']:.2f} s"
                print(f"stop {k + 1:2d}: {shown} (process {_s(f['exit_s'])}, HTTP "
                      f"{_s(f['http_s'])}, 3D view {_s(f['viser_s'])}, emulator "
                      f"{_s(f['emulator_s'])}; exit code {f['code']})", flush=True)
    ended = [f["stop_s"] for f in stops if f["stop_s"] is not None]
    limit_s = settings["limit_s"]
    summary = {"repeats": args.repeats, "ended": len(ended),
               "within_limit": sum(1 for s in ended if s <= limit_s), "limit_s": limit_s,
               "max_s": max(ended) if len(ended) == len(stops) else None,
               "median_s": statistics.median(ended) if ended else None, "stops": stops}
    if args.json:
        print(json.dumps(summary))
    else:
        print(f"{summary['within_limit']} of {args.repeats} stops within {limit_s:g} s; "
              f"max {_s(summary['max_s'])}, median {_s(summary['median_s'])}")
    return 0 if summary["within_limit"] == args.repeats else 1


def scenario_csv(path: Path, seconds: float) -> Path:

    from twin.tower.offline import write_scenario_csv
    from twin.tower.scenario import load_scenario
    return write_scenario_csv(load_scenario("standstill"), seconds, path)


def _s(v: float | None) -> str:
    return "-" if v is None else f"{v:.2f} s"
