"""Supervision and state that survives a restart, against a real ``twin serve`` (uvicorn,
the embedded emulator in its own process, zenoh peer mode on loopback, no multicast).

- A car's twin that fails (made to, by the test-only hook ``TWIN_FAULT_INJECT``, see
  twin/live/faults.py: a set that passes the parameter checks and still breaks the model
  should not exist) is marked failed with the reason in ``/api/cars`` and ``/api/health``
  (degraded) while the other car goes on; ``POST /api/cars/{car}/restart``, a new
  parameter set and activating a version start it again.
- ``kill -9`` of the embedded emulator: degraded within seconds, then the emulator is
  restarted and the health is ok again, samples flowing; a twin (here in this process)
  starts again on the restarted emulator's streams.
- The server killed with SIGKILL and started again on the same data directory: the
  parameter version in force, the last gap result and a finished identification run
  (GET and its adopt URL) are still there; a corrupt state file is skipped.
- The dashboard (headless Chromium, skipped without it) shows the degraded health and
  the failed car, and its restart button starts the car again.
"""

from __future__ import annotations

import json
import os
import signal
import time
from pathlib import Path

import path_helpers
import pytest
from server_helpers import ServedTwin, live_run_server_config, wait_run

from twin import params as params_mod
from twin.live.faults import ENV as FAULT_ENV
from twin.procs import wait_for
from twin.server.stop_bench import emulator_pid

pytestmark = pytest.mark.integration

CAR1, CAR2 = "rottweil/car1", "rottweil/car2"
D_KEY = "bearing.d_Nms_per_rad"


def car(served, name: str) -> dict | None:
    return next((c for c in served.client.get("/api/cars").json() if c["car"] == name), None)


def health(served) -> dict:
    return served.anonymous.get("/api/health").json()


def outputs(served, name: str) -> int:
    return car(served, name)["health"]["outputs"]


def flowing(served, name: str, seconds: float = 1.5) -> bool:
    """The car's twin produces output over ``seconds``."""
    before = outputs(served, name)
    time.sleep(seconds)
    return outputs(served, name) > before


def current_damping() -> list[float]:
    return list(params_mod.load().values[D_KEY])


# ---- a failed car ---------------------------------------------------------------------------
@pytest.fixture
def fault_trigger(tmp_path, monkeypatch):
    """The server started with TWIN_FAULT_INJECT=car_step:<file>: a car named in the
    file fails at its next step."""
    trigger = tmp_path / "fault"
    monkeypatch.setitem(path_helpers.ENV, FAULT_ENV, f"car_step:{trigger}")
    return trigger


def fail(served, trigger: Path, name: str) -> dict:
    trigger.write_text(name + "\n")
    entry = wait_for(lambda: (c := car(served, name)) and c["status"] == "failed" and c,
                     10, f"{name} marked failed")
    trigger.unlink()
    return entry


def test_a_failed_car_is_marked_failed_and_started_again(tmp_path, fault_trigger):
    with ServedTwin(tmp_path / "data", scenario="standstill", speed=1.0, viser=False,
                    extra=("--emulator-cars", "2")) as s:
        for name in (CAR1, CAR2):
            s.wait_for_car(name, samples=500)
        # (a first run compiles the model with numba: the twin then works off a backlog
        # whose batches arrived seconds ago, and the health says so until it has)
        h = wait_for(lambda: (x := health(s))["status"] == "ok" and x, 60, "health ok")
        assert h.get("reasons") == [] and h.get("cars_failed") == [], h
        assert {c["car"]: c["status"] for c in s.client.get("/api/cars").json()} == \
            {CAR1: "running", CAR2: "running"}

        entry = fail(s, fault_trigger, CAR1)
        print(f"\nfailed: {entry['reason']}")
        assert "InjectedFaultError" in entry["reason"] and entry["reason"].startswith("stepping")
        assert entry["health"]["status"] == "failed"
        h = health(s)
        assert h["status"] == "degraded" and h["cars_failed"] == [CAR1]
        assert any(r.startswith(f"car {CAR1}: failed") and "InjectedFaultError" in r
                   for r in h["reasons"]), h["reasons"]
        # the other car goes on (one worker thread steps both), the failed one stays down
        assert flowing(s, CAR2) and car(s, CAR2)["status"] == "running"
        assert not flowing(s, CAR1, 1.0) and car(s, CAR1)["status"] == "failed"

        # restart: the token, a known car
        assert s.anonymous.post(f"/api/cars/{CAR1}/restart").status_code == 401
        r = s.client.post("/api/cars/rottweil/car9/restart")
        assert r.status_code == 404 and "car9" in r.json()["detail"]
        r = s.client.post(f"/api/cars/{CAR1}/restart")
        assert r.status_code == 200, r.text
        assert r.json()["status"] == "running" and r.json()["reason"] is None
        assert flowing(s, CAR1)
        assert health(s)["status"] == "ok"

        # a new parameter set starts it again
        fail(s, fault_trigger, CAR1)
        assert health(s)["status"] == "degraded"
        d = current_damping()
        r = s.client.put("/api/params", json={"values": {D_KEY: [v * 1.01 for v in d]},
                                              "note": "supervision test"})
        assert r.status_code == 201, r.text
        wait_for(lambda: car(s, CAR1)["status"] == "running", 10, "running on the new set")
        assert flowing(s, CAR1) and health(s)["status"] == "ok"

        # and so does activating a version
        fail(s, fault_trigger, CAR1)
        r = s.client.post("/api/params/versions/1/activate")
        assert r.status_code == 200, r.text
        wait_for(lambda: car(s, CAR1)["status"] == "running", 10, "running on version 1")
        assert flowing(s, CAR1) and flowing(s, CAR2)
        h = health(s)
        assert h["status"] == "ok", h
        assert car(s, CAR1)["health"]["failures"] == 3
        assert "the twin failed" in s.proc.stderr


# ---- the embedded emulator killed ------------------------------------------------------
def test_a_killed_emulator_is_restarted(tmp_path):
    with ServedTwin(tmp_path / "data", scenario="standstill", speed=1.0, viser=False) as s:
        s.wait_for_car(CAR1, samples=500)
        h = wait_for(lambda: (x := health(s))["status"] == "ok" and x, 60, "health ok")
        assert h["emulator"] == "running"
        pid = wait_for(lambda: emulator_pid(s.proc.p.pid), 5, "the emulator's process")
        t_kill = time.monotonic()
        os.kill(pid, signal.SIGKILL)
        h = wait_for(lambda: (x := health(s))["status"] == "degraded" and x, 5,
                     "degraded after the kill", poll_s=0.05)
        t_degraded = time.monotonic() - t_kill
        print(f"\ndegraded after {t_degraded:.2f} s: {h['reasons']}")
        assert h["emulator_last_exit_code"] == -signal.SIGKILL
        assert any(r.startswith("emulator: exited with code -9, restarting in")
                   for r in h["reasons"]), h["reasons"]
        # degraded, without a break, until the new emulator's data reach the twin
        seen = []
        deadline = time.monotonic() + 40
        while (h := health(s))["status"] != "ok" and time.monotonic() < deadline:
            seen.append(h["reasons"])
            time.sleep(0.1)
        t_ok = time.monotonic() - t_kill
        assert h["status"] == "ok", h
        waiting = [r for rs in seen for r in rs if "no data from it yet" in r]
        print(f"ok again after {t_ok:.2f} s; on the way: {waiting[-1:]}")
        assert waiting, seen
        # the emulator is the hub: without it the server's session is linked to nobody
        assert any(r.startswith("bus: connected to no peer") for rs in seen for r in rs), seen
        assert h["emulator_restarts"] == 1 and h["emulator_last_exit_code"] == -9
        assert h["emulator"].startswith("running (restarted 1 time(s)")
        new_pid = emulator_pid(s.proc.p.pid)
        assert new_pid is not None and new_pid != pid
        assert flowing(s, CAR1, 1.0)
        entry = car(s, CAR1)
        assert entry["status"] == "running" and entry["stale_s"] < 1.0
        assert "restarted (restart 1" in s.proc.stderr
        assert "restarting it in 1.0 s" in s.proc.stderr

        # killed again before it ran [supervision] emulator_restart_reset_s: twice the wait
        os.kill(new_pid, signal.SIGKILL)
        wait_for(lambda: "restarting it in 2.0 s" in s.proc.stderr, 5, "the doubled wait")
        h = wait_for(lambda: (x := health(s))["status"] == "ok" and x, 40, "ok again")
        assert h["emulator_restarts"] == 2 and flowing(s, CAR1, 1.0)


def test_the_twin_restarts_on_a_restarted_emulator(tmp_path):
    """``twin emulate`` killed and started again on the same hub, followed by a LiveTwin
    in this process (a real zenoh session, peer mode on loopback): the new emulator's
    streams start again at sequence 0 on a clock that starts again, and the twin starts
    again on them instead of refusing them as time running backwards until the new clock
    passes the old one."""
    from path_helpers import cleanup, hub_endpoint, twin

    from twin.bus.session import load_bus_config, open_session
    from twin.live.runner import LiveTwin
    hub = hub_endpoint()
    em = em2 = session = live = None
    try:
        em = twin("emulate", "--hub", hub, "--scenario", "standstill")
        em.wait_line("twin emulate:")
        session = open_session(load_bus_config().with_hub(hub), is_hub=False)
        live = LiveTwin(session, params=params_mod.load())
        rt = wait_for(lambda: live.cars.get("multi/rottweil/car1"), 60, "the car")
        # 6 s of samples: more than the new emulator sends before this session has found
        # it again (zenoh retries the hub every 1 s, doubling up to 4 s), so the first
        # batch it sees has a lower sequence number than the last one of the old emulator
        wait_for(lambda: rt.twin is not None and rt.twin.health.samples > 6000, 60,
                 "6 s of samples")
        em.p.send_signal(signal.SIGKILL)
        em.p.wait(timeout=10)
        em2 = twin("emulate", "--hub", hub, "--scenario", "standstill")
        em2.wait_line("twin emulate:")
        t_up = time.monotonic()
        wait_for(lambda: rt.restarts >= 1, 30, "the twin restarted on the new streams")
        wait_for(lambda: rt.twin.health.samples > 500, 30, "samples of the new emulator")
        t_flow = time.monotonic() - t_up
        drops = live.drops.as_dict()
        print(f"\nrestarted on the new emulator's streams; 500 samples {t_flow:.2f} s after "
              f"its start; drops {drops}")
        assert rt.status == "running" and rt.failures == 0
        assert not any("time backwards" in d for d in drops.values()), drops
    finally:
        if live is not None:
            live.close(drain_s=1.0)
        if session is not None:
            session.close()
        cleanup(em, em2)


# ---- state that survives a restart -------------------------------------------------------


def test_state_survives_a_killed_server(tmp_path):
    data = tmp_path / "data"
    extra = ("--config", live_run_server_config(tmp_path))
    with ServedTwin(data, scenario="standstill", speed=5.0, viser=False, extra=extra) as s:
        s.wait_for_car(CAR1, samples=25_000, timeout_s=120)
        r = s.client.post("/api/gap", json={"live": {"car": CAR1, "window_s": 20}})
        assert r.status_code == 200, r.text
        gap = r.json()
        r = s.client.post("/api/ident/runs", json={"car": CAR1, "actuator": "1",
                                                   "frequencies_hz": [4.7, 5.5, 6.0]})
        assert r.status_code == 202, r.text
        run = wait_run(s, r.json()["id"])
        assert run["status"] == "done", run["error"]
        d = current_damping()
        for k in (1.01, 1.02):
            r = s.client.put("/api/params", json={"values": {D_KEY: [v * k for v in d]}})
            assert r.status_code == 201, r.text
        assert s.client.post("/api/params/versions/2/activate").status_code == 200
        versions = s.anonymous.get("/api/params/versions").json()
        run = s.anonymous.get(f"/api/ident/runs/{run['id']}").json()  # with its wall_s
        s.proc.p.send_signal(signal.SIGKILL)  # no chance to save anything on the way out
        s.proc.p.wait(timeout=10)

    with ServedTwin(data, scenario="standstill", speed=5.0, viser=False, extra=extra) as s:
        now = s.anonymous.get("/api/params").json()
        assert now["version"] == 2, "the version in force before the kill is in force"
        assert s.anonymous.get("/api/params/versions").json() == versions
        r = s.anonymous.get("/api/gap/last")
        assert r.status_code == 200, r.text
        assert r.json() == gap
        kept = s.anonymous.get(f"/api/ident/runs/{run['id']}")
        assert kept.status_code == 200, kept.text
        assert kept.json() == run
        assert [x["id"] for x in s.anonymous.get("/api/ident/runs").json()] == [run["id"]]
        s.proc.p.send_signal(signal.SIGKILL)
        s.proc.p.wait(timeout=10)

    # what a kill mid-write could leave, and files damaged otherwise: skipped, logged
    (data / "params" / ".active.json.1234.tmp").write_text('{"vers')
    (data / "params" / "v0009.json").write_text("{ not json")
    (data / "state" / "runs" / "r77.json").write_text('{"schema": "multi-twin.server.i')
    with ServedTwin(data, scenario="standstill", speed=5.0, viser=False, extra=extra) as s:
        assert s.anonymous.get("/api/params").json()["version"] == 2
        assert s.anonymous.get(f"/api/ident/runs/{run['id']}").json() == run
        assert "r77.json" in s.proc.stderr and "v0009.json" in s.proc.stderr
        adopted = s.client.post(run["result"]["adopt_url"], json={"force": True})
        assert adopted.status_code == 201, adopted.text
        # a version number is never reused, not even one whose file is unreadable
        assert adopted.json()["version"] == 10 and adopted.json()["run"] == run["id"]
        info = s.anonymous.get(f"/api/ident/runs/{run['id']}").json()["info"]
        assert info["adopted"][-1]["version"] == 10
        assert not list((data / "params").glob(".*.tmp"))
        doc = json.loads((data / "state" / "runs" / f"{run['id']}.json").read_text())
        assert doc["run"]["info"]["adopted"][-1]["version"] == 10
        s.client.put("/api/params", json={"values": {D_KEY: d}})  # v11, in force
    # damaged state files: the server starts without them, and says so
    (data / "state" / "gap_last.json").write_text('{"verdict": "param')
    (data / "params" / "active.json").write_text("[]")
    with ServedTwin(data, scenario="standstill", speed=5.0, viser=False, extra=extra) as s:
        # no readable active.json: the newest version holding the set the server starts
        # from (Table 1, version 1; version 11 has the adopted stiffness)
        assert s.anonymous.get("/api/params").json()["version"] == 1
        assert s.anonymous.get("/api/gap/last").status_code == 404
        assert "gap_last.json" in s.proc.stderr and "active.json" in s.proc.stderr
        assert s.anonymous.get(f"/api/ident/runs/{run['id']}").json()["info"]["adopted"]


# ---- the dashboard -----------------------------------------------------------------------
@pytest.mark.browser
def test_the_dashboard_shows_a_failed_car_and_degraded(tmp_path, fault_trigger):
    """Headless Chromium (skipped without it): the pill turns amber ("server degraded")
    with the reason in the banner, the car is drawn failed with its reason and a restart
    button; the button starts it again and the pill is green again."""
    from browser_helpers import CHROMIUM, CHROMIUM_ARGS, artifact, chromium_available
    missing = chromium_available()
    if missing is not None:
        pytest.skip(missing)
    from playwright.sync_api import sync_playwright

    with ServedTwin(tmp_path / "data", scenario="standstill", speed=1.0, viser=False) as s, \
            sync_playwright() as pw:
        s.wait_for_car(CAR1, samples=500)
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1440, "height": 960})
            page.set_default_timeout(20_000)
            page.goto(s.dashboard_url)
            page.wait_for_selector("body[data-ready=true]")
            page.wait_for_selector("#server-status[data-state=ok]", timeout=60_000)
            assert page.is_hidden("#health-banner")
            fail(s, fault_trigger, CAR1)
            # the pill refreshes every 5 s, the car list every 2 s
            page.wait_for_selector("#server-status[data-state=warn]", timeout=15_000)
            assert page.text_content("#server-status").startswith("server degraded")
            assert f"car {CAR1}: failed" in page.text_content("#health-reasons")
            assert "InjectedFaultError" in page.get_attribute("#server-status", "title")
            item = page.wait_for_selector(f'#car-list li[data-car="{CAR1}"][data-health=bad]')
            assert "twin failed: stepping: InjectedFaultError" in item.inner_text()
            page.screenshot(path=str(artifact("supervision-degraded.png")))
            page.click(f'#car-list li[data-car="{CAR1}"] button.car-restart')
            page.wait_for_selector(f'#car-list li[data-car="{CAR1}"][data-health=ok]',
                                   timeout=15_000)
            page.wait_for_selector("#server-status[data-state=ok]", timeout=15_000)
            assert page.is_hidden("#health-banner")
            assert car(s, CAR1)["status"] == "running"
        finally:
            browser.close()
