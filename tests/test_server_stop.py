"""Stops that always finish (issue 14, item 3), against a real ``twin serve`` (uvicorn,
viser, the embedded emulator in its own process, zenoh peer mode on loopback, no
multicast).

- After a stretch of mixed use (``kill -9`` of the embedded emulator and its restart,
  WebSocket clients of ``/api/stream`` that never read, an upload, a live
  identification run commanding the tower), SIGTERM ends the process, closes its HTTP
  and 3D-view ports and ends every emulator process it started within 5 s; three times,
  the first with the clients backed up (the server's socket buffers to them full: the
  close it sends cannot get out). Before, uvicorn waited for those clients for ever.
- A second SIGTERM during the stop ends the process at once (exit code 143) after a last
  log line, the emulator child with it. Before, uvicorn ignored it (only a second
  SIGINT forces its exit) and went on waiting.

``twin bench stop --repeats N`` measures the same stop N times (README).
"""

from __future__ import annotations

import signal
import time

import pytest
from server_helpers import ServedTwin

from twin.procs import wait_for
from twin.server.config import load_config
from twin.server.stop_bench import (
    CAR,
    alive,
    emulator_pid,
    mixed_use,
    port_open,
    scenario_csv,
    silent_stream_client,
    stop_and_time,
)

pytestmark = pytest.mark.integration

LIMIT_S = 5.0  # issue 14: every part gone within 5 s of the signal


@pytest.fixture(scope="module")
def settings():
    return load_config()["stop_bench"]


@pytest.fixture(scope="module")
def recording(tmp_path_factory, settings):
    return scenario_csv(tmp_path_factory.mktemp("upload") / "upload.csv",
                        settings["upload_s"])


def serve(path, settings) -> ServedTwin:
    return ServedTwin(path, scenario="standstill", speed=settings["emulator_speed"])


@pytest.mark.parametrize("back_up", [True, False, False], ids=["backed-up", "2", "3"])
def test_sigterm_after_mixed_use_ends_every_part_within_5_s(tmp_path, settings, recording,
                                                            back_up):
    s = serve(tmp_path / "data", settings)
    sockets = []
    try:
        use = mixed_use(s.url, s.port, s.token, s.proc.p.pid, recording, settings, back_up)
        sockets = use["sockets"]
        if back_up:
            assert min(use["send_queues"]) > 100_000, use["send_queues"]
        f = stop_and_time(s.proc.p, [s.port, s.viser_port], use["emulators"],
                          settings["watch_s"])
        print(f"\nstop: {f}")
        assert f["stop_s"] is not None, f"not every part ended: {f}\n{s.log_tail()}"
        assert f["stop_s"] <= LIMIT_S, f"{f}\n{s.log_tail()}"
        # every part ended within the deadline: nothing abandoned
        assert f["code"] == 0, f"{f}\n{s.log_tail()}"
        assert "twin serve: stopped in" in s.proc.stderr
    finally:
        for sock in sockets:
            sock.close()
        s.close()


def test_a_second_signal_ends_it_at_once(tmp_path, settings):
    s = serve(tmp_path / "data", settings)
    sockets = []
    try:
        s.wait_for_car(CAR, samples=500)
        sockets = [silent_stream_client(s.port, CAR, settings["ws_rcvbuf_bytes"],
                                        settings["ws_rate_hz"]) for _ in range(3)]
        r = s.client.post("/api/ident/runs", json={
            "car": CAR, "actuator": "1", "frequencies_hz": [5.0, 6.0, 7.0],
            "amplitude_N": 200.0, "source": "live"})
        assert r.status_code == 202, r.text
        run_id = r.json()["id"]
        wait_for(lambda: s.anonymous.get(f"/api/ident/runs/{run_id}").json()["status"]
                 == "running", 30, "the run running")
        em = emulator_pid(s.proc.p.pid)
        assert em is not None
        s.proc.p.send_signal(signal.SIGTERM)
        s.proc.wait_line("SIGTERM: stopping", 10)  # it takes over a second: 3D view, emulator
        assert s.proc.p.poll() is None, "the first stop should not be over yet"
        t0 = time.monotonic()
        s.proc.p.send_signal(signal.SIGTERM)
        code = s.proc.p.wait(timeout=LIMIT_S)
        took = time.monotonic() - t0
        print(f"\nended {took:.3f} s after the second signal, code {code}")
        assert code == 128 + signal.SIGTERM, s.log_tail()
        assert took < 1.0, s.log_tail()
        wait_for(lambda: s.proc.lines and "ended at once" in s.proc.lines[-1][1], 2,
                 "the last log line")
        # SIGKILL for the emulator child (it would get SIGTERM from the kernel, later)
        wait_for(lambda: not alive(em), 1.0, "the emulator gone", poll_s=0.02)
        assert not port_open(s.port) and not port_open(s.viser_port)
    finally:
        for sock in sockets:
            sock.close()
        s.close()
