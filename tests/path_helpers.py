"""Helpers of the data-path integration tests (test_path_*.py): processes on free
loopback ports, their stderr lines, clean-up, and reading recordings. No tests here.

Every process is a separate ``python -m twin.cli ...`` (or ``python -c``) running zenoh
in peer mode on 127.0.0.1 with multicast scouting off (config/bus.toml); every test kills
what it started in a ``finally`` block (terminate, then kill).
"""

from __future__ import annotations

import json
import os
import queue
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from twin.bus import wire
from twin.procs import free_port  # noqa: F401 (the tests take it from here)
from twin.record import mcap_io

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}
CAR = "multi/rottweil/car1"
TWIN = "twin/rottweil/car1"
OUTPUT = f"{TWIN}/output/imu/cabin"  # the twin's prediction and residual, side by side
SENSOR_KEYS = [f"{CAR}/imu/cabin", f"{CAR}/imu/sledge", f"{CAR}/actuator/1/state",
               f"{CAR}/actuator/2/state", f"{CAR}/travel"]
DEMO = ROOT / "config" / "scenarios" / "demo.toml"
STRUCTURAL = ROOT / "config" / "scenarios" / "structural_mode.toml"


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def hub_endpoint() -> str:
    return f"tcp/127.0.0.1:{free_port()}"


class Proc:
    """A child process whose stderr is read by a thread: lines with arrival times."""

    def __init__(self, args, name: str = ""):
        self.name = name or " ".join(map(str, args[:3]))
        self.t_spawn = time.time()
        self.p = subprocess.Popen([sys.executable, *map(str, args)], cwd=ROOT, env=ENV,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                  text=True)
        self.lines: list[tuple[float, str]] = []
        self._q: queue.Queue = queue.Queue()
        self._t = threading.Thread(target=self._read, daemon=True)
        self._t.start()

    def _read(self):
        for line in self.p.stderr:
            item = (time.time(), line.rstrip("\n"))
            self.lines.append(item)
            self._q.put(item)
        self._q.put(None)

    def wait_line(self, word: str, timeout_s: float = 30.0) -> float:
        """Block until a stderr line contains ``word``; its arrival time (time.time)."""
        for t, line in self.lines:
            if word in line:
                return t
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                item = self._q.get(timeout=0.1)
            except queue.Empty:
                continue
            if item is None:
                raise AssertionError(f"{self.name}: ended ({self.p.poll()}) before "
                                     f"{word!r}:\n{self.stderr}")
            if word in item[1]:
                return item[0]
        raise AssertionError(f"{self.name}: no {word!r} within {timeout_s} s:\n"
                             f"{self.stderr}")

    @property
    def stderr(self) -> str:
        return "\n".join(line for _, line in self.lines)

    def finish(self, timeout_s: float = 60.0) -> str:
        """Wait for the end; stdout. Raises if it fails or does not end in time.

        stdout is read by a thread of its own (a full pipe would stall the child) and
        stderr stays with its reader: ``communicate`` would read stderr too, closing it
        under that thread and taking its last lines."""
        out: list[str] = []
        reader = threading.Thread(target=lambda: out.append(self.p.stdout.read()),
                                  daemon=True)
        reader.start()
        self.p.wait(timeout=timeout_s)
        reader.join(timeout=5)
        self._t.join(timeout=5)
        assert self.p.returncode == 0, f"{self.name}: exit {self.p.returncode}:\n" \
                                       f"{self.stderr}"
        return out[0] if out else ""

    def json(self, timeout_s: float = 60.0) -> dict:
        return json.loads(self.finish(timeout_s))

    def interrupt(self) -> None:
        if self.p.poll() is None:
            self.p.send_signal(2)


def cleanup(*procs) -> None:
    """Terminate what still runs, then kill what does not stop."""
    for pr in procs:
        if pr is not None and pr.p.poll() is None:
            pr.p.terminate()
    for pr in procs:
        if pr is None:
            continue
        try:
            pr.p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            pr.p.kill()
            pr.p.wait(timeout=5)


def twin(*args, name: str = "") -> Proc:
    return Proc(["-m", "twin.cli", *args], name=name or f"twin {args[0]}")


def batches(path, prefix: str = "") -> dict[str, list[wire.Batch]]:
    """The decoded batches of a recording by key, in recorded order."""
    rec = mcap_io.read_recording(path)
    out: dict[str, list[wire.Batch]] = {}
    for m in rec.messages:
        if m.key.startswith(prefix) and m.batch is not None:  # None: the twin's health
            out.setdefault(m.key, []).append(m.batch)
    return out


def series(bs: list[wire.Batch]) -> tuple[np.ndarray, np.ndarray]:
    """Concatenated sample times (ns) and rows of a key's batches."""
    return (np.concatenate([b.times_ns() for b in bs]),
            np.vstack([b.data for b in bs]))


def residual_series(recorded: dict[str, list[wire.Batch]], key: str = OUTPUT
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Sample times (ns) and the residual (n, 6) of a car's twin output batches."""
    t, rows = series(recorded[key])
    return t, rows[:, wire.OUTPUT_RESIDUAL]


def noise_only_scenario(tmp_path) -> Path:
    """The demo with no excitation, no rides (trips far in the future), smooth rails:
    only the sensors' noise (and bias, quantization) is left."""
    p = tmp_path / "noise_only.toml"
    p.write_text(f'base = "{DEMO}"\nname = "noise only"\n\n[excitation]\namplitude_N = 0.0\n'
                 '\n[rail]\nroughness_m = 0.0\n\n[ride]\n'
                 'trips = [[1.0e6, 20.0, 1.5, 0.5, 1.0]]\nperiod_s = 2.0e6\n')
    return p


def live_run(tmp_path, seconds, speed, scenario=None, record_keys=None, tag="live"):
    """emulator (the hub) -> twin live -> recorder, for ``seconds`` of data at ``speed``;
    returns the recording's path and the twin's summary. The emulator waits until the
    twin and the recorder subscribe; the twin works off its queue before it reports."""
    hub, out = hub_endpoint(), tmp_path / f"{tag}.mcap"
    em = live = rec = None
    scenario_args = ["--scenario", scenario] if scenario is not None else []
    keys_args = ["--keys", *record_keys] if record_keys else []
    try:
        em = twin("emulate", *scenario_args, "--hub", hub, "--duration", seconds, "--speed",
                  speed, "--wait", "30", "--peers", "2", "--json")
        em.wait_line("twin emulate:")
        # the recorder first: a twin that joins after it learns its subscription as it
        # connects, so none of its first outputs go out before the recorder's route is
        # there (the other way round, a loaded machine lost 78 of 1000 in CI)
        rec = twin("record", out, "--hub", hub, *keys_args, "--json")
        rec.wait_line("recording")
        live = twin("live", "--hub", hub, "--json")
        em.wait_line("subscribers ready")
        em.json(timeout_s=60)
        live.interrupt()
        summary = live.json()
        rec.interrupt()
        rec.json()
    finally:
        cleanup(em, live, rec)
    return out, summary
