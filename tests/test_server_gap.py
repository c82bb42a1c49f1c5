"""The gap diagnosis over the REST API against a real ``twin serve`` (uvicorn, the
embedded emulator over zenoh on loopback): a recording with a known unmodelled effect,
the live twin's window, refusals, one diagnosis at a time; and the live hub's window
built from the real twin core.

What each test checks:
- the hub keeps the twin's inputs row for row beside the measured cabin IMU, and a
  window starts after the newest break in time (a restarted twin);
- before any diagnosis ``GET /api/gap/last`` is 404; a POST needs the token (401), a
  body of one of the two shapes (422 otherwise), a stored recording (404) or a car on
  the bus (404);
- a 40 s recording of the ``fig6_cabin_mode`` scenario (a 23 Hz cabin mode in y) gives
  the ``multi-twin.gap.v1`` object: verdict, ranking, gap map shares summing to 1,
  per-axis NRMSE, signals, the parameter version in force; ``/last`` gives it back;
- a file without the sledge IMU (an EVA-625 export) is refused with 422 naming it;
- a second POST while one runs gets 409 and the first still finishes;
- the live car's last window is diagnosed (source ``live <car>``, its duration); a
  window too short to diagnose is refused with 422, and the slot is free again;
- an MCAP the server's bus recorder wrote is diagnosed (its car found in it); a car the
  recording does not hold is refused with 422.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest
from server_helpers import ServedTwin, scenario_recording

from twin import params as params_mod
from twin.live.car import CarTwin
from twin.procs import wait_for
from twin.server.live_hub import LiveHub
from twin.tower.offline import scenario_columns
from twin.tower.scenario import load_scenario

CAR = "rottweil/car1"
EVA = next((Path(__file__).parent / "data" / "eva625").iterdir())
REC = "fig6_cabin_mode.csv"
TOP_KEYS = {"schema", "source", "car", "duration_s", "fs_hz", "verdict", "found",
            "description", "where", "map", "ranking", "noise_floor", "gap", "segments",
            "steps", "conditions", "signals", "elapsed_s"}


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    return scenario_recording(tmp_path_factory.mktemp("rec") / REC, "fig6_cabin_mode", 40.0)


@pytest.fixture(scope="module")
def served(tmp_path_factory, recording):
    with ServedTwin(tmp_path_factory.mktemp("serve"), scenario="standstill", speed=2.0,
                    viser=False) as s:
        r = s.client.post("/api/recordings",
                          files={"file": (REC, recording.read_bytes(), "text/csv")})
        assert r.status_code == 201, r.text
        yield s


# ---- the live window, from the real twin core ----------------------------------------------
def feed(hub: LiveHub, twin: CarTwin, cols: dict, t0_ns: int, batch: int = 10) -> list:
    """The emulator's columns through the twin in bus-sized batches, outputs to the hub;
    the outputs."""
    streams = {"cabin": np.column_stack([cols[f"cabin_{c}"] for c in IMU]),
               "sledge": np.column_stack([cols[f"sledge_{c}"] for c in IMU]),
               "actuator1": np.column_stack([cols["f1"], cols["i1"], *[cols["f1"] * 0] * 3]),
               "actuator2": np.column_stack([cols["f2"], cols["i2"], *[cols["f2"] * 0] * 3]),
               "travel": np.column_stack([cols["s"], cols["v"], cols["a"]])}
    outs = []
    for k in range(0, len(cols["t"]), batch):
        for name, data in streams.items():
            twin.add(name, t0_ns + k * twin.dt_ns, data[k:k + batch])
        while (out := twin.process()) is not None:
            hub.on_output(f"multi/{CAR}", out)
            outs.append(out)
    return outs


IMU = ("ax", "ay", "az", "gx", "gy", "gz")


def test_the_hub_keeps_the_twins_inputs_row_for_row():
    params = params_mod.load()
    cols = scenario_columns(load_scenario("demo"), 4.0)
    hub = LiveHub(buffer_s=60.0)
    twin = CarTwin(params, 1_000_000)
    outs = feed(hub, twin, cols, 0)
    buf = hub.car(CAR)
    data = buf.gap_data(3.0)
    n = len(data)
    assert n == 3000 and data.fs_hz == pytest.approx(1000.0)
    assert data.source == f"live {CAR}" and data.car == CAR
    # the window is the newest 3 s the twin has stepped: rows k0 .. k0 + n of the input
    k0 = int(round(data.t_s[0] * 1000))
    rows = slice(k0, k0 + n)
    want = {"cabin": [cols[f"cabin_{c}"][rows] for c in IMU],
            "sledge": [cols[f"sledge_{c}"][rows] for c in IMU],
            "forces_N": [cols["f1"][rows], cols["f2"][rows]],
            "travel": [cols["s"][rows], cols["v"][rows], cols["a"][rows]]}
    for name, columns in want.items():
        got = getattr(data, name)
        assert got.dtype == np.float64
        np.testing.assert_allclose(got, np.column_stack(columns), rtol=2e-7, atol=1e-6,
                                   err_msg=name)
    # the hub's measured ring and the gap window agree on the cabin accelerations
    t, measured, _, residual = buf.last_seconds(3.0)
    np.testing.assert_array_equal(t, data.t_s)
    np.testing.assert_allclose(measured, data.cabin[:, :3], rtol=0, atol=0)
    # the residual is the twin's own, not measured minus predicted again
    twins = np.concatenate([o.residual[:, :3] for o in outs])[-len(t):]
    np.testing.assert_array_equal(residual, twins.astype(np.float32))

    # a twin restarted on the same car (new parameters) 10 s later in sensor time: the
    # window does not reach back over the jump
    feed(hub, CarTwin(params, 1_000_000), {k: v[:1500] for k, v in cols.items()},
         10_000_000_000)
    after = buf.gap_data(30.0)
    assert after.t_s[0] >= 10.0 and np.all(np.diff(after.t_s) == pytest.approx(1e-3))
    assert len(after) < 1500


# ---- the API ---------------------------------------------------------------------------------
@pytest.mark.integration
def test_refusals_before_any_diagnosis(served):
    r = served.anonymous.get("/api/gap/last")
    assert r.status_code == 404 and "no gap diagnosis" in r.json()["detail"]
    assert served.anonymous.get("/api/gap/status").json() == {"running": False, "last": None}
    assert served.anonymous.post("/api/gap", json={"recording": REC}).status_code == 401
    bad = [{}, {"nope": 1}, {"recording": 5}, {"recording": ""},
           {"recording": REC, "live": {"car": CAR}}, {"live": {"car": CAR, "window_s": -1}},
           {"live": {"car": CAR, "window_s": 1e9}}, {"live": {"window_s": 10}},
           {"live": {"car": CAR, "extra": 1}}, {"recording": "../../etc/passwd.csv"},
           {"recording": "noext"}, [], "text"]
    for body in bad:
        r = served.client.post("/api/gap", json=body)
        assert r.status_code == 422, (body, r.status_code, r.text)
        assert r.json()["detail"]
    r = served.client.post("/api/gap", content=b"{not json",
                           headers={"Content-Type": "application/json"})
    assert r.status_code == 422
    r = served.client.post("/api/gap", json={"recording": "gone.csv"})
    assert r.status_code == 404 and "gone.csv" in r.json()["detail"]
    r = served.client.post("/api/gap", json={"live": {"car": "nowhere/car9"}})
    assert r.status_code == 404 and "nowhere/car9" in r.json()["detail"]
    assert served.anonymous.get("/api/gap/last").status_code == 404


def check_shape(body: dict) -> None:
    assert set(body) >= TOP_KEYS, TOP_KEYS - set(body)
    assert body["schema"] == "multi-twin.gap.v1"
    m = body["map"]
    assert m["axes"] == ["ax", "ay", "az", "gx", "gy", "gz"]
    n_bands = len(m["bands_hz"])
    assert n_bands >= 2 and all(lo < hi for lo, hi in m["bands_hz"])
    for key in ("share", "share_after"):
        grid = np.array(m[key], dtype=float)
        assert grid.shape == (6, n_bands), key
        assert np.all(grid >= 0) and grid.sum() == pytest.approx(1.0, abs=1e-6), key
    assert isinstance(body["ranking"], list)
    if body["verdict"] != "none":  # at the noise floor there is nothing to rank
        assert body["ranking"], "no candidate effect ranked"
    for entry in body["ranking"]:
        assert {"effect", "params", "n_params", "gap_before", "gap_after", "shrink",
                "score", "evidence"} <= set(entry)
    gap = body["gap"]
    assert set(gap["nrmse_before"]) == set(m["axes"]) == set(gap["nrmse_after"])
    sig = body["signals"]
    n = len(sig["t_s"])
    assert 100 < n < 20000 and sig["axis"] in m["axes"]
    assert len(sig["measured"]) == len(sig["twin"]) == len(sig["twin_plus_effect"]) == n
    assert body["verdict"] in {*(e["effect"] for e in body["ranking"]), "none", "unexplained"}
    assert all(s["kind"] in ("excitation", "ride", "rest") for s in body["segments"])


@pytest.mark.integration
def test_a_recording_with_a_structural_mode(served):
    version = served.anonymous.get("/api/params").json()["version"]
    t0 = time.monotonic()
    r = served.client.post("/api/gap", json={"recording": REC})
    took = time.monotonic() - t0
    assert r.status_code == 200, r.text
    body = r.json()
    print(f"\ngap diagnosis of a 40 s recording: {took:.1f} s over HTTP, verdict "
          f"{body['verdict']}, found {body['found']}, {body['description']!r}")
    check_shape(body)
    assert body["source"] == REC  # the name the user knows, not the server's path
    assert body["duration_s"] == pytest.approx(40.0, rel=0.01)
    assert body["fs_hz"] == pytest.approx(1000.0, rel=1e-3)
    assert body["server"]["params_version"] == version
    assert body["server"]["request"] == {"recording": REC}
    # the scenario's one unmodelled effect: a 23 Hz cabin plate mode in y
    assert body["verdict"] == "structural_mode", body["description"]
    assert body["ranking"][0]["effect"] == "structural_mode"
    assert body["gap"]["after"] < body["gap"]["before"]
    # the mode acts along y: the largest part of the gap is in ay, the fitted direction y
    assert body["where"][0]["axis"] == "ay", body["where"][0]
    assert abs(body["ranking"][0]["params"]["direction"][1]) > 0.9
    assert body["found_params"]["structural_mode"]["f_hz"] == pytest.approx(23.0, rel=0.02)
    assert served.anonymous.get("/api/gap/last").json() == body
    status = served.anonymous.get("/api/gap/status").json()
    assert status["running"] is False and status["last"]["verdict"] == "structural_mode"


@pytest.mark.integration
def test_a_file_without_the_twins_inputs_is_refused(served):
    r = served.client.post("/api/recordings",
                           files={"file": (EVA.name, EVA.read_bytes(), "text/plain")})
    assert r.status_code == 201, r.text
    r = served.client.post("/api/gap", json={"recording": EVA.name})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert EVA.name in detail and "recordings/" not in detail, detail


@pytest.mark.integration
def test_one_diagnosis_at_a_time(served):
    first: dict = {}

    def run():
        first["response"] = served.client.post("/api/gap", json={"recording": REC})

    worker = threading.Thread(target=run)
    worker.start()
    try:
        status = {}
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and worker.is_alive():
            status = served.anonymous.get("/api/gap/status").json()
            if status["running"]:
                break
            time.sleep(0.02)
        assert status.get("running"), "the first diagnosis was never seen running"
        assert status["request"] == {"recording": REC}
        r = served.client.post("/api/gap", json={"live": {"car": CAR, "window_s": 20}})
        assert r.status_code == 409, r.text
        assert "running" in r.json()["detail"] and REC in r.json()["detail"]
    finally:
        worker.join(timeout=180)
    assert first["response"].status_code == 200, first["response"].text
    assert served.anonymous.get("/api/gap/status").json()["running"] is False


@pytest.mark.integration
def test_the_live_window(served):
    served.wait_for_car(CAR, samples=30_000, timeout_s=120)
    r = served.client.post("/api/gap", json={"live": {"car": CAR, "window_s": 30}})
    assert r.status_code == 200, r.text
    body = r.json()
    print(f"\nlive gap diagnosis (standstill): verdict {body['verdict']}, "
          f"{body['description']!r}, {body['elapsed_s']:.1f} s")
    check_shape(body)
    assert body["source"] == f"live {CAR}" and body["car"] == CAR
    assert body["duration_s"] == pytest.approx(30.0, rel=0.02)
    assert body["server"]["request"] == {"live": {"car": CAR, "window_s": 30.0}}


@pytest.mark.integration
def test_a_live_window_too_short_is_refused(served):
    """Two seconds cannot be diagnosed (the twin's start alone takes longer to settle):
    an InputError of the diagnosis, 422, not a server error."""
    r = served.client.post("/api/gap", json={"live": {"car": CAR, "window_s": 2}})
    assert r.status_code == 422, r.text
    assert r.json()["detail"]
    assert served.anonymous.get("/api/gap/status").json()["running"] is False


@pytest.mark.integration
def test_an_mcap_recording_of_the_bus(served):
    """The server's own bus recorder, then the diagnosis of that MCAP (one car in it)."""
    def twin_samples() -> tuple[int, float]:
        entry = next(c for c in served.client.get("/api/cars").json() if c["car"] == CAR)
        return entry["health"]["samples"], entry["fs_hz"]

    served.wait_for_car(CAR)  # (when run on its own: the car's first data)
    start, fs_hz = twin_samples()
    r = served.client.post("/api/recordings/start", json={"name": "gap-bus.mcap"})
    assert r.status_code == 201, r.text
    # 16 s of sensor time on the bus (8 s at 2 x real time on an idle machine)
    wait_for(lambda: twin_samples()[0] - start >= 16.0 * fs_hz, 120.0,
             "16 s of the car's data", poll_s=0.2)
    assert served.client.post("/api/recordings/stop").status_code == 200
    r = served.client.post("/api/gap", json={"recording": "gap-bus.mcap"})
    assert r.status_code == 200, r.text
    body = r.json()
    check_shape(body)
    assert body["source"] == "gap-bus.mcap" and body["car"] == CAR
    assert 12.0 < body["duration_s"] < 20.0
    r = served.client.post("/api/gap", json={"recording": "gap-bus.mcap", "car": "x/car9"})
    assert r.status_code == 422 and "x/car9" in r.json()["detail"], r.text
    assert "recordings/" not in r.json()["detail"]
