"""The REST API against a real ``twin serve`` (uvicorn, the embedded emulator over zenoh
on loopback, viser): every endpoint, refusals that leave the state untouched, the
identification run lifecycle, the browser stream."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest
from server_helpers import ServedTwin
from websockets.sync.client import connect

from twin import params as params_mod
from twin.comfort.config import load_config as comfort_config
from twin.comfort.report import analyse
from twin.comfort.sources import read_cabin
from twin.model.car import CarModel
from twin.model.linear import linearize
from twin.procs import wait_for
from twin.record import mcap_io

pytestmark = pytest.mark.integration

EVA = next((Path(__file__).parent / "data" / "eva625").iterdir())
CAR = "rottweil/car1"
C_KEY = "bearing.c_Nm_per_rad"


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    data = tmp_path_factory.mktemp("serve")
    with ServedTwin(data, scenario="standstill", speed=2.0,
                    extra=("--max-upload-bytes", 400_000)) as s:
        s.wait_for_car(CAR, samples=3000)
        yield s


def table1():
    return params_mod.load()


# ---- health, docs -----------------------------------------------------------------------
def test_health_and_openapi(served):
    h = served.anonymous.get("/api/health").json()
    assert h["status"] == "ok" and h["bus"] is True
    assert h["viser_url"].startswith("http://127.0.0.1:")
    assert served.anonymous.get("/docs").status_code == 200
    paths = served.anonymous.get("/openapi.json").json()["paths"]
    for p in ("/api/params", "/api/model/modes", "/api/model/frf", "/api/ident/runs",
              "/api/comfort", "/api/recordings", "/api/cars", "/api/scene"):
        assert p in paths


def test_docs_load_their_scripts_from_the_server(served):
    """/docs and /redoc: every script and style sheet from this server (an offline tower
    network has no CDN), and each of them there."""
    import re
    for page, needs in (("/docs", "swagger-ui-bundle.js"), ("/redoc", "redoc.standalone.js")):
        html = served.anonymous.get(page).text
        urls = re.findall(r'(?:src|href)="([^"]+)"', html)
        assert any(u.endswith(needs) for u in urls), (page, urls)
        assert not [u for u in urls if "//" in u], (page, urls)
        assert "googleapis" not in html and "cdn." not in html, page
        for u in urls:
            r = served.anonymous.get(u)
            assert r.status_code == 200 and len(r.content) > 100, (page, u, r.status_code)


def test_schema_bounds_are_the_configured_ones(served):
    """The request bounds the schema states are the config's, not numbers of the code."""
    from twin.ident.config import load_config as load_ident_config
    from twin.server.config import load_config
    cfg, plan = load_config(), load_ident_config()["plan"]
    schemas = served.anonymous.get("/openapi.json").json()["components"]["schemas"]
    run = schemas["RunRequest"]["properties"]
    assert run["amplitude_N"]["maximum"] == cfg["ident_runs"]["max_amplitude_N"]
    steps = run["frequencies_hz"]["anyOf"][0]
    assert steps["maxItems"] == cfg["ident_runs"]["max_steps"]
    assert steps["items"]["exclusiveMaximum"] == plan["fs_hz"] / 4
    assert run["recording"]["anyOf"][0]["maxLength"] == cfg["uploads"]["max_name_chars"]
    window = schemas["LiveWindow"]["properties"]["window_s"]
    assert window["maximum"] == cfg["live"]["buffer_s"]
    scale = schemas["SceneChoice"]["properties"]["deflection_scale"]["anyOf"][0]
    assert (scale["minimum"], scale["maximum"]) == (cfg["scene"]["deflection_scale_min"],
                                                    cfg["scene"]["deflection_scale_max"])
    over = {"car": CAR, "frequencies_hz": [5.5],
            "amplitude_N": cfg["ident_runs"]["max_amplitude_N"] * 1.01}
    r = served.client.post("/api/ident/runs", json=over)
    assert r.status_code == 422 and "amplitude_N" in r.json()["detail"], r.text


def test_dashboard_page_is_served(served):
    r = served.anonymous.get("/")
    assert r.status_code == 200 and "<html" in r.text.lower()


# ---- parameters ---------------------------------------------------------------------------
def test_params_units_and_choices(served):
    body = served.anonymous.get("/api/params").json()
    by_key = {v["key"]: v for v in body["values"]}
    assert by_key[C_KEY]["unit"] == "N m/rad" or "N" in by_key[C_KEY]["unit"]
    assert {v["source"] for v in body["values"]} == {"table1", "chosen"}
    assert by_key[C_KEY]["value"] == table1()[C_KEY]


def test_params_refused_set_leaves_the_old_one(served):
    before = served.anonymous.get("/api/params").json()
    bad = {"values": {C_KEY: [-1.0, 2.0, 3.0]}, "note": "negative stiffness"}
    assert served.anonymous.put("/api/params", json=bad).status_code == 401
    r = served.client.put("/api/params", json=bad)
    assert r.status_code == 422
    assert C_KEY in r.json()["detail"] and "> 0" in r.json()["detail"]
    r = served.client.put("/api/params", json={"values": {"no.such_key": 1}})
    assert r.status_code == 422 and "no.such_key" in r.json()["detail"]
    assert served.anonymous.get("/api/params").json() == before


def test_params_versions_and_activate(served):
    start = served.anonymous.get("/api/params").json()["version"]
    c = list(np.array(table1()[C_KEY]) * 1.1)
    r = served.client.put("/api/params", json={"values": {C_KEY: c}, "note": "stiffer"})
    assert r.status_code == 201
    new = r.json()
    assert new["version"] > start and new["changed"] == [C_KEY]
    versions = served.anonymous.get("/api/params/versions").json()
    assert [v["version"] for v in versions if v["active"]] == [new["version"]]
    modes = served.anonymous.get("/api/model/modes").json()
    assert modes["version"] == new["version"]
    r = served.client.post(f"/api/params/versions/{start}/activate")
    assert r.status_code == 200
    assert served.anonymous.get("/api/params").json()["version"] == start
    assert served.anonymous.get("/api/params/versions/99999").status_code == 404
    assert served.client.post("/api/params/versions/99999/activate").status_code == 404


# ---- model ------------------------------------------------------------------------------
def test_modes_are_the_linearized_models(served):
    body = served.anonymous.get("/api/model/modes").json()
    expected = [m.f_hz for m in linearize(CarModel(table1())).modes()]
    got = [m["f_hz"] for m in body["modes"]]
    np.testing.assert_allclose(got, expected, rtol=1e-9)
    assert set(body["modes"][0]["shape"]) == {"alpha_b", "beta_b", "gamma_b"}


def test_frf_matches_the_linear_model(served):
    r = served.anonymous.get("/api/model/frf", params={"input": "f2", "point": "P0",
                                                        "f_lo_hz": 2, "f_hi_hz": 20, "n": 7})
    body = r.json()
    H = linearize(CarModel(table1())).frf(body["f_hz"], "f2", "P0")
    np.testing.assert_allclose(body["channels"]["az"]["mag_mps2_per_N"], np.abs(H[:, 2]),
                               rtol=1e-9)
    assert np.geomspace(2, 20, 7) == pytest.approx(body["f_hz"])
    for bad in ({"input": "f3"}, {"point": "nowhere"}, {"f_lo_hz": 10, "f_hi_hz": 5},
                {"n": 1}, {"f_lo_hz": -1}):
        assert served.anonymous.get("/api/model/frf", params=bad).status_code == 422, bad


# ---- live ---------------------------------------------------------------------------------
def test_cars_lists_the_emulated_car_with_health(served):
    cars = served.anonymous.get("/api/cars").json()
    entry = next(c for c in cars if c["car"] == CAR)
    h = entry["health"]
    assert h["samples"] > 0 and h["outputs"] > 0
    assert entry["fs_hz"] == pytest.approx(1000.0, rel=1e-3)
    assert entry["stale_s"] < 10.0  # seconds since the last batch: the car is live


def test_stream_moves_and_carries_all_three_signals(served):
    ws_url = served.url.replace("http", "ws") + f"/api/stream?car={CAR}&rate_hz=50"
    with connect(ws_url, open_timeout=10) as ws:
        msgs = [json.loads(ws.recv(timeout=10)) for _ in range(5)]
    t = np.concatenate([m["t_s"] for m in msgs])
    assert np.all(np.diff(t) > 0), "stream time must increase across messages"
    assert msgs[0]["decimation"] == 20
    # block means of 20 samples at 1 kHz (a parameter change restarts the twin: a gap)
    assert np.mean(np.abs(np.diff(t) - 0.02) < 2e-4) > 0.9
    m = msgs[-1]
    for part in ("measured_mps2", "predicted_mps2", "residual_mps2"):
        assert set(m[part]) == {"ax", "ay", "az"}
    # the twin's residual against measured minus predicted as the hub keeps them: float32
    # at 9.81 (1 ulp 9.5e-7) and three values rounded to 1e-6
    np.testing.assert_allclose(np.array(m["measured_mps2"]["az"])
                               - np.array(m["predicted_mps2"]["az"]),
                               m["residual_mps2"]["az"], atol=2.5e-6)
    assert np.mean(m["measured_mps2"]["az"]) == pytest.approx(9.81, abs=0.1)


def test_stream_of_an_unknown_car_closes_with_a_reason(served):
    from websockets.exceptions import ConnectionClosed
    ws_url = served.url.replace("http", "ws") + "/api/stream?car=nowhere/car9"
    with connect(ws_url, open_timeout=10) as ws, pytest.raises(ConnectionClosed) as info:
        ws.recv(timeout=30)
    assert info.value.rcvd.code == 4404 and "nowhere/car9" in info.value.rcvd.reason


def test_scene_choice(served):
    body = served.anonymous.get("/api/scene").json()
    assert body["viser_url"].startswith("http://127.0.0.1:")
    assert served.anonymous.post("/api/scene", json={"car": CAR}).status_code == 401
    r = served.client.post("/api/scene", json={"car": CAR, "deflection_scale": 50})
    assert r.status_code == 200 and r.json()["deflection_scale"] == 50
    assert served.client.post("/api/scene", json={"car": "x/y"}).status_code == 404
    assert served.client.post("/api/scene", json={"deflection_scale": -1}).status_code == 422


# ---- comfort ------------------------------------------------------------------------------
def test_live_comfort(served):
    r = served.anonymous.get("/api/comfort", params={"car": CAR, "window_s": 5})
    assert r.status_code == 200, r.text
    body = r.json()
    for axis in ("x", "y", "z"):
        assert body[axis]["a95_pkpk"] > 0
        assert body[axis]["vdi2057_band"]
    assert body["duration_s"] == pytest.approx(5.0, rel=0.01)
    assert served.anonymous.get("/api/comfort", params={"car": "x/y"}).status_code == 404
    r = served.anonymous.get("/api/comfort", params={"car": CAR, "window_s": -3})
    assert r.status_code == 422


def test_uploaded_eva_file_gives_the_cli_report(served):
    expected = analyse(read_cabin(EVA, comfort_config()["input"]), comfort_config()).to_dict()
    files = {"file": (EVA.name, EVA.read_bytes(), "text/plain")}
    assert served.anonymous.post("/api/comfort", files=files).status_code == 401
    body = served.client.post("/api/comfort", files=files).json()
    for axis in ("x", "y", "z"):
        assert body[axis]["a95_pkpk"] == pytest.approx(expected[axis]["a95_pkpk"], rel=1e-12)


def test_comfort_refuses_bad_files(served):
    bad = {"file": ("bad.csv", b"t,cabin_ax,cabin_ay,cabin_az\n0,1,2\n", "text/csv")}
    r = served.client.post("/api/comfort", files=bad)
    assert r.status_code == 422 and r.json()["detail"].startswith("bad.csv:")
    big = {"file": ("big.csv", b"0" * 500_000, "text/csv")}
    assert served.client.post("/api/comfort", files=big).status_code == 413
    assert served.client.post("/api/comfort", json={"recording": "none.csv"}).status_code \
        == 404
    assert served.client.post("/api/comfort", json={"nope": 1}).status_code == 422


# ---- recordings -----------------------------------------------------------------------------
def test_recordings_upload_download_delete(served):
    files = {"file": (EVA.name, EVA.read_bytes(), "text/plain")}
    r = served.client.post("/api/recordings", files=files)
    assert r.status_code == 201, r.text
    assert r.json()["format"] == "evimp1"
    listed = {e["name"]: e for e in served.anonymous.get("/api/recordings").json()}
    assert listed[EVA.name]["size_bytes"] == EVA.stat().st_size
    assert served.anonymous.get(f"/api/recordings/{EVA.name}").content == EVA.read_bytes()
    assert served.client.post("/api/recordings", files=files).status_code == 409
    r = served.client.post("/api/comfort", json={"recording": EVA.name})
    assert r.status_code == 200 and r.json()["z"]["a95_pkpk"] > 0
    assert served.anonymous.delete(f"/api/recordings/{EVA.name}").status_code == 401
    assert served.client.delete(f"/api/recordings/{EVA.name}").status_code == 204
    assert served.anonymous.get(f"/api/recordings/{EVA.name}").status_code == 404
    assert served.client.delete(f"/api/recordings/{EVA.name}").status_code == 404


def test_bad_uploads_are_refused_and_nothing_stored_changes(served):
    good = {"file": ("keep.csv", EVA.read_bytes(), "text/plain")}
    assert served.client.post("/api/recordings", files=good).status_code == 201
    before = served.anonymous.get("/api/recordings").json()
    cases = [
        ({"file": ("torn.csv", b"EVIMP1\n1,2\nnot numbers\n", "text/plain")}, 422),
        ({"file": ("broken.mcap", b"\x89MCAP0\r\n" + b"\0" * 100, "application/x")}, 422),
        ({"file": ("../escape.csv", EVA.read_bytes(), "text/plain")}, 422),
        ({"file": ("noext", EVA.read_bytes(), "text/plain")}, 422),
        ({"file": ("big.csv", b"1" * 500_000, "text/plain")}, 413),
        ({"file": ("keep.csv", b"t,ax,ay,az\n", "text/plain")}, 409),
    ]
    for files, code in cases:
        r = served.client.post("/api/recordings", files=files)
        assert r.status_code == code, (files["file"][0], r.status_code, r.text)
        assert r.json()["detail"]
    assert served.client.post("/api/recordings", data={"x": "1"}).status_code == 422
    assert served.anonymous.get("/api/recordings").json() == before
    assert served.anonymous.get("/api/recordings/keep.csv").content == EVA.read_bytes()


def test_recording_the_bus(served, tmp_path):
    assert served.anonymous.post("/api/recordings/start", json={}).status_code == 401
    assert served.client.post("/api/recordings/stop").status_code == 409
    r = served.client.post("/api/recordings/start", json={"name": "bus.mcap"})
    assert r.status_code == 201, r.text
    assert served.client.post("/api/recordings/start", json={}).status_code == 409
    active = wait_for(lambda: (a := served.anonymous.get("/api/recordings/active").json())
                      ["messages"] > 0 and a, 30, "the recording's first messages")
    assert active["active"]
    summary = served.client.post("/api/recordings/stop").json()
    assert summary["total_messages"] > 0 and summary["dropped"] == {}
    listed = {e["name"]: e for e in served.anonymous.get("/api/recordings").json()}
    assert listed["bus.mcap"]["format"] == "mcap"
    local = tmp_path / "bus.mcap"
    download = served.anonymous.get("/api/recordings/bus.mcap")
    assert download.headers["content-type"] == "application/vnd.mcap"
    assert 'filename="bus.mcap"' in download.headers["content-disposition"]
    local.write_bytes(download.content)
    counts = mcap_io.read_recording(local).counts()
    assert counts[f"multi/{CAR}/imu/cabin"] > 0
    assert counts[f"twin/{CAR}/output/imu/cabin"] > 0
    assert sum(counts.values()) == summary["total_messages"]
    r = served.client.post("/api/recordings/start", json={"keys": ["multi//x"]})
    assert r.status_code == 422 and "multi//x" in r.json()["detail"]
    assert served.anonymous.get("/api/recordings/active").json() == {"active": False}


def test_scene_plays_back_a_recording(served):
    """After test_recording_the_bus: the twin runs over bus.mcap, the 3D view plays it."""
    r = served.client.post("/api/scene", json={"recording": "bus.mcap"})
    assert r.status_code == 200, r.text
    assert r.json()["mode"] == "playback" and r.json()["recording"] == "bus.mcap"
    assert r.json()["car"] == CAR
    r = served.client.post("/api/scene", json={"mode": "live"})
    assert r.json()["mode"] == "live"
    assert served.client.post("/api/scene", json={"recording": "keep.csv"}).status_code \
        == 422
    assert served.client.post("/api/scene", json={"recording": "gone.mcap"}).status_code \
        == 404


# ---- identification runs -------------------------------------------------------------------
def wait_run(served, run_id: str, until: set[str], timeout_s: float = 240.0) -> tuple[dict, set]:
    """Poll a run until its status is in ``until``; the run and the progress steps seen."""
    seen = set()
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        run = served.anonymous.get(f"/api/ident/runs/{run_id}").json()
        if run.get("progress"):
            seen.add((run["progress"]["step"], run["progress"]["of"]))
        if run["status"] in until:
            return run, seen
        time.sleep(0.25)
    raise AssertionError(f"run {run_id} still {run['status']} after {timeout_s} s")


def test_ident_requests_are_checked(served):
    ok = {"car": CAR, "actuator": "1", "frequencies_hz": [5.5], "amplitude_N": 100}
    assert served.anonymous.post("/api/ident/runs", json=ok).status_code == 401
    for bad in ({**ok, "actuator": "3"}, {**ok, "amplitude_N": -5},
                {**ok, "frequencies_hz": []}, {**ok, "source": "recording"},
                {**ok, "source": "recording", "recording": "missing.csv"},
                {**ok, "car": "not a car"}):
        r = served.client.post("/api/ident/runs", json=bad)
        assert r.status_code == 422, (bad, r.status_code, r.text)
    assert served.anonymous.get("/api/ident/runs/nope").status_code == 404
    assert served.client.delete("/api/ident/runs/nope").status_code == 404
    assert served.client.post("/api/ident/runs/nope/adopt").status_code == 404


def test_ident_live_run_lifecycle_and_adopt(served):
    start_version = served.anonymous.get("/api/params").json()["version"]
    req = {"car": CAR, "actuator": "1", "frequencies_hz": [5.0, 5.5, 6.0],
           "amplitude_N": 200.0, "source": "live"}
    r = served.client.post("/api/ident/runs", json=req)
    assert r.status_code == 202, r.text
    run = r.json()
    assert run["status"] in ("queued", "running")
    assert served.client.post("/api/ident/runs", json=req).status_code == 409
    assert served.client.post(f"/api/ident/runs/{run['id']}/adopt").status_code == 409
    done, seen = wait_run(served, run["id"], {"done", "failed", "aborted"})
    assert done["status"] == "done", done.get("error")
    assert {s for s, n in seen} >= {1, 2, 3} and {n for s, n in seen} == {3}
    res = done["result"]
    assert res["responses"][0]["f_hz"] == pytest.approx([5.0, 5.5, 6.0], rel=1e-3)
    assert set(res["fit"]["params"]) and res["fitted"][0]["f_hz"]
    assert run["id"] in [x["id"] for x in served.anonymous.get("/api/ident/runs").json()]
    # an unusable fit is refused unless forced (tests/test_ident_adopt.py)
    assert isinstance(res["usable"], bool)
    adopted = served.client.post(res["adopt_url"], json={"force": not res["usable"]})
    assert adopted.status_code == 201, adopted.text
    assert adopted.json()["forced"] is (not res["usable"])
    assert adopted.json()["version"] > start_version and adopted.json()["changed"]
    served.client.post(f"/api/params/versions/{start_version}/activate")


def test_ident_abort(served):
    req = {"car": CAR, "actuator": "2", "frequencies_hz": [5.0, 6.0, 7.0],
           "amplitude_N": 200.0}
    run = served.client.post("/api/ident/runs", json=req).json()
    wait_run(served, run["id"], {"running"}, timeout_s=30)
    # the run streams: its first commands are out (it noted the lead it keeps)
    wait_for(lambda: served.anonymous.get(f"/api/ident/runs/{run['id']}").json()["info"]
             .get("lead_samples"), 30, "the run's first commands")
    assert served.anonymous.delete(f"/api/ident/runs/{run['id']}").status_code == 401
    r = served.client.delete(f"/api/ident/runs/{run['id']}")
    assert r.status_code == 200
    final, _ = wait_run(served, run["id"], {"aborted", "failed", "done"}, timeout_s=30)
    assert final["status"] == "aborted"
