"""The edges of ``twin serve`` a hostile user tried (issue 14, item 5), against a real
server: every error an RFC 9457 problem of one shape (no plain-text 500, no server
paths), names checked for length and characters, files checked for a physical sampling
rate and duration before they are stored, 404 for a car that does not exist, ``Origin``
checked on the WebSocket, and the 3D view's controls locked to viewers that gave the
token (a real viser client over its WebSocket)."""

from __future__ import annotations

import json
import logging
import threading
import time
from http import HTTPStatus
from pathlib import Path

import httpx
import numpy as np
import pytest
from path_helpers import free_port
from server_helpers import TOKEN, ServedTwin
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import connect

from twin.bus import wire
from twin.params import config_dir
from twin.procs import wait_for
from twin.record import mcap_io

EVA = next((Path(__file__).parent / "data" / "eva625").iterdir())
CAR = "rottweil/car1"
ALLOWED = "https://tower.example"


@pytest.fixture(scope="module")
def served(tmp_path_factory):
    data = tmp_path_factory.mktemp("edges")
    text = (config_dir() / "server.toml").read_text()
    assert "allowed_origins = []" in text
    cfg = data / "server.toml"
    cfg.write_text(text.replace("allowed_origins = []", f'allowed_origins = ["{ALLOWED}"]'))
    with ServedTwin(data / "serve", scenario="standstill", speed=1.0,
                    extra=("--config", cfg, "--max-upload-bytes", 400_000)) as s:
        s.wait_for_car(CAR, samples=1000)
        yield s


def evimp1(fs: str, rows: int = 200) -> bytes:
    """An EVA-625 export: EVIMP1, the declared sampling rate, rows x y z noise (mg)."""
    t = np.arange(rows)
    lines = [f"{np.sin(k / 7):.3f} {np.cos(k / 5):.3f} {0.1 * np.sin(k / 3):.3f} 50.0"
             for k in t]
    return ("EVIMP1\n" + fs + "\n" + "\n".join(lines) + "\n").encode()


def stored(served) -> list:
    return served.anonymous.get("/api/recordings").json()


def assert_error_shape(r: httpx.Response, status: int) -> dict:
    """An RFC 9457 problem: its media type, type, title, status, detail and instance."""
    assert r.status_code == status, (r.status_code, r.text)
    assert r.headers["content-type"] == "application/problem+json", r.text
    body = r.json()
    assert isinstance(body["detail"], str) and body["detail"], body
    assert body["status"] == status, body
    assert body["type"] == "about:blank" and body["title"] == HTTPStatus(status).phrase, body
    assert body["instance"] == r.request.url.path, body
    assert set(body) <= {"type", "title", "status", "detail", "instance", "errors",
                         "error_id"}, body
    return body


def multipart_with_raw_name(name: bytes, content: bytes) -> tuple[bytes, dict]:
    """A form whose file name is sent byte for byte (httpx would escape a NUL)."""
    b = "edge-boundary-0123"
    body = (f"--{b}\r\nContent-Disposition: form-data; name=\"file\"; filename=\"".encode()
            + name + b"\"\r\nContent-Type: text/plain\r\n\r\n" + content
            + f"\r\n--{b}--\r\n".encode())
    return body, {"content-type": f"multipart/form-data; boundary={b}"}


# ---- one shape for every error -------------------------------------------------------------
@pytest.mark.integration
def test_validation_errors_are_a_problem_with_the_list_in_errors(served):
    r = served.client.post("/api/ident/runs", json={"car": CAR, "amplitude_N": -5})
    body = assert_error_shape(r, 422)
    assert "amplitude_N" in body["detail"]
    assert any(e["loc"][-1] == "amplitude_N" for e in body["errors"])
    assert all(set(e) == {"loc", "msg", "type"} for e in body["errors"])


@pytest.mark.integration
def test_http_errors_have_the_same_shape(served):
    body = assert_error_shape(served.anonymous.get("/api/no/such/route"), 404)
    assert body["detail"] == "Not Found" and "errors" not in body
    r = served.anonymous.post("/api/recordings/start", json={})
    assert_error_shape(r, 401)
    assert r.headers["www-authenticate"] == "Bearer"
    assert_error_shape(served.client.post("/api/comfort", content=b"x",
                                          headers={"content-type": "text/plain"}), 415)


def test_an_unexpected_exception_is_a_logged_json_500(tmp_path, caplog):
    """The handler of create_app on a real uvicorn (loopback): a route that fails with an
    exception nobody expected answers the error shape, with nothing of the exception."""
    import uvicorn

    from twin import params as params_mod
    from twin.server.app import create_app
    from twin.server.config import load_config
    from twin.server.state import build_state
    secret = "/var/secret/tmp/upload-4711 broke"

    def fails():
        raise RuntimeError(secret)

    params = params_mod.load()
    app = create_app(build_state(load_config(), TOKEN, tmp_path, params))
    app.add_api_route("/api/fails", fails)
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=free_port(),
                                           log_level="critical"))
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        wait_for(lambda: server.started or not thread.is_alive(), 30, "uvicorn started",
                 poll_s=0.02)
        assert server.started
        with caplog.at_level(logging.ERROR, logger="twin.server"):
            r = httpx.get(f"http://127.0.0.1:{server.config.port}/api/fails", timeout=30)
        body = assert_error_shape(r, 500)
        assert body["detail"] == "internal error (logged)" and body["error_id"]
        assert secret not in r.text and "RuntimeError" not in r.text
        logged = [rec for rec in caplog.records if body["error_id"] in rec.getMessage()]
        assert logged and logged[0].exc_info and secret in str(logged[0].exc_info[1])
    finally:
        server.should_exit = True
        thread.join(timeout=10)


# ---- names ----------------------------------------------------------------------------------
@pytest.mark.integration
@pytest.mark.parametrize("name", [b"n" * 300 + b".txt",          # over 255 bytes
                                  b"e" * 125 + b".txt",          # 129 characters
                                  "\u00e9".encode() * 70 + b".txt",  # 74 chars, 144 bytes
                                  b"ride\x00.txt", b"ride\x07.txt", b"a\\b.txt"])
def test_comfort_refuses_bad_names_as_json(served, name):
    body, headers = multipart_with_raw_name(name, EVA.read_bytes())
    r = served.client.post("/api/comfort", content=body, headers=headers)
    detail = assert_error_shape(r, 422)["detail"]
    assert detail.startswith("file name"), detail


@pytest.mark.integration
@pytest.mark.parametrize("name", [b"n" * 300 + b".txt", b"ride\x00.txt",
                                  "\u00e9".encode() * 70 + b".txt"])
def test_recordings_refuse_bad_names_and_store_nothing(served, name):
    before = stored(served)
    body, headers = multipart_with_raw_name(name, EVA.read_bytes())
    r = served.client.post("/api/recordings", content=body, headers=headers)
    assert_error_shape(r, 422)
    assert stored(served) == before


@pytest.mark.integration
def test_a_run_on_a_recording_named_with_a_nul_is_a_422(served):
    r = served.client.post("/api/ident/runs", json={"car": CAR, "source": "recording",
                                                    "recording": "a\u0000b.csv"})
    assert "U+0000" in assert_error_shape(r, 422)["detail"]


@pytest.mark.integration
def test_upload_errors_name_the_file_not_the_servers_path(served):
    files = {"file": ("torn.csv", b"EVIMP1\n100\nnot numbers\n", "text/plain")}
    for route in ("/api/recordings", "/api/comfort"):
        detail = assert_error_shape(served.client.post(route, files=files), 422)["detail"]
        assert detail.startswith("torn.csv"), (route, detail)
        assert ".upload" not in detail and "/tmp" not in detail and "/" not in \
            detail.split(":")[0], (route, detail)


# ---- sampling rates and durations ---------------------------------------------------------
@pytest.mark.integration
@pytest.mark.parametrize("fs", ["1e308", "0.5", "1e6"])
def test_an_unphysical_declared_rate_is_refused_everywhere(served, fs):
    files = {"file": (f"fs-{fs}.txt", evimp1(fs), "text/plain")}
    before = stored(served)
    for route in ("/api/recordings", "/api/comfort"):
        detail = assert_error_shape(served.client.post(route, files=files), 422)["detail"]
        assert detail.startswith(f"fs-{fs}.txt") and f"{float(fs):g} Hz" in detail, detail
        assert "max_sampling_rate_hz" in detail
    assert stored(served) == before


@pytest.mark.integration
def test_a_csv_whose_time_column_says_1_GHz_is_refused(served):
    t = np.arange(100) * 1e-9
    rows = "\n".join(f"{x:.12g},0.1,0.2,9.8" for x in t)
    files = {"file": ("fast.csv", f"t,ax,ay,az\n{rows}\n".encode(), "text/csv")}
    before = stored(served)
    detail = assert_error_shape(served.client.post("/api/recordings", files=files),
                                422)["detail"]
    assert "fast.csv" in detail and "1e+09 Hz" in detail
    assert stored(served) == before


@pytest.mark.integration
def test_a_recording_longer_than_max_duration_is_refused(served):
    files = {"file": ("long.txt", evimp1("1", rows=7300), "text/plain")}  # 7300 s at 1 Hz
    for route in ("/api/recordings", "/api/comfort"):
        detail = assert_error_shape(served.client.post(route, files=files), 422)["detail"]
        assert "long.txt" in detail and "max_duration_s" in detail, detail


@pytest.mark.integration
def test_an_mcap_with_1_ns_sample_intervals_is_refused(served, tmp_path):
    path = tmp_path / "fast.mcap"
    writer = mcap_io.RecordingWriter(path)
    imu = wire.KIND_BY_NAME["imu"]
    for k in range(5):
        batch = wire.Batch(imu, k, 1_000_000 + 10 * k, 1, np.zeros((10, 6)), 0)
        writer.add(f"multi/{CAR}/imu/cabin", batch)
    writer.close()
    files = {"file": ("fast.mcap", path.read_bytes(), "application/octet-stream")}
    before = stored(served)
    detail = assert_error_shape(served.client.post("/api/recordings", files=files),
                                422)["detail"]
    assert detail.startswith("fast.mcap") and "1e+09 Hz" in detail, detail
    assert stored(served) == before


@pytest.mark.integration
def test_the_real_eva_export_is_still_accepted(served):
    files = {"file": (EVA.name, EVA.read_bytes(), "text/plain")}
    r = served.client.post("/api/comfort", files=files)
    assert r.status_code == 200, r.text


# ---- a car that does not exist ------------------------------------------------------------
@pytest.mark.integration
def test_a_run_for_an_unknown_car_is_a_404(served):
    r = served.client.post("/api/ident/runs", json={"car": "nowhere/car9", "actuator": "1",
                                                    "frequencies_hz": [5.5]})
    assert "nowhere/car9" in assert_error_shape(r, 404)["detail"]
    assert all(run["car"] != "nowhere/car9"
               for run in served.anonymous.get("/api/ident/runs").json())
    # a malformed name is still the run's own 422 (what a car name looks like)
    r = served.client.post("/api/ident/runs", json={"car": "not a car"})
    assert_error_shape(r, 422)


def ws_url(served, car=CAR) -> str:
    return served.url.replace("http", "ws") + f"/api/stream?car={car}"


@pytest.mark.integration
def test_a_stream_of_a_malformed_car_closes_at_once(served):
    t0 = time.monotonic()
    with connect(ws_url(served, "a/b/c"), open_timeout=10) as ws, \
            pytest.raises(ConnectionClosed) as info:
        ws.recv(timeout=30)
    assert time.monotonic() - t0 < 3.0  # not after the wait for a car to appear
    assert info.value.rcvd.code == 4404 and "tower/car" in info.value.rcvd.reason


# ---- Origin on the WebSocket --------------------------------------------------------------
@pytest.mark.integration
@pytest.mark.parametrize("origin", ["http://evil.example", "http://127.0.0.1:1", "null",
                                    "https://tower.example:8443"])
def test_a_stream_from_another_origin_is_refused_before_accept(served, origin):
    with pytest.raises(InvalidStatus) as info:
        connect(ws_url(served), open_timeout=10, origin=origin)
    assert info.value.response.status_code == 403


@pytest.mark.integration
def test_same_origin_and_allowed_origins_stream(served):
    for origin in (f"http://127.0.0.1:{served.port}", f"http://localhost:{served.port}",
                   ALLOWED):
        with connect(ws_url(served), open_timeout=10, origin=origin) as ws:
            msg = json.loads(ws.recv(timeout=10))
        assert msg["car"] == CAR and msg["t_s"], origin


# ---- the 3D view's controls ---------------------------------------------------------------
class ViserClient:
    """A viser viewer over its WebSocket, as the browser client talks to it."""

    def __init__(self, port: int):
        import viser
        self.ws = connect(f"ws://127.0.0.1:{port}", open_timeout=10, max_size=None,
                          subprotocols=[f"viser-v{viser.__version__}"])
        self.gui: dict[str, dict] = {}  # label -> creation message
        self.updates: list[tuple[str, dict]] = []  # (uuid, updates) from the server

    def pump(self, seconds: float) -> None:
        import msgspec
        import zstandard
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            try:
                raw = self.ws.recv(timeout=max(0.01, end - time.monotonic()))
            except TimeoutError:
                return
            size, csize = int.from_bytes(raw[:8], "little"), int.from_bytes(raw[8:16],
                                                                             "little")
            inner = zstandard.ZstdDecompressor().decompress(raw[16:16 + csize],
                                                            max_output_size=size)
            for m in msgspec.msgpack.decode(inner)["messages"]:
                props = m.get("props")
                if isinstance(props, dict) and "label" in props and "uuid" in m:
                    self.gui[props["label"]] = m
                elif isinstance(m.get("updates"), dict) and "uuid" in m:
                    self.updates.append((m["uuid"], m["updates"]))

    def wait_update(self, label: str, prop: str, value, timeout_s: float = 5.0) -> bool:
        """Pump until the server sets ``prop`` of the control ``label`` to ``value``."""
        uuid = self.gui[label]["uuid"]
        end = time.monotonic() + timeout_s
        seen = 0
        while True:
            if any(u == uuid and up.get(prop) == value for u, up in self.updates[seen:]):
                return True
            seen = len(self.updates)
            if time.monotonic() >= end:
                return False
            self.pump(min(0.2, end - time.monotonic()))

    def send(self, message) -> None:
        import msgspec
        self.ws.send(msgspec.msgpack.encode(message.as_serializable_dict()))

    def register(self) -> None:
        """viser counts a viewer as connected after its first camera message."""
        from viser import _messages as vm
        self.send(vm.ViewerCameraMessage((1.0, 0.0, 0.0, 0.0), (3.0, -3.0, 1.0), 1.0, 0.01,
                                         100.0, 480, 640, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0)))

    def set(self, label: str, value) -> None:
        from viser import _messages as vm
        self.send(vm.GuiUpdateMessage(self.gui[label]["uuid"], {"value": value}))

    def close(self) -> None:
        self.ws.close()


def scene_scale(served) -> float:
    return served.anonymous.get("/api/scene").json()["deflection_scale"]


def wait_scale(served, value: float, timeout_s: float = 5.0) -> bool:
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if scene_scale(served) == value:
            return True
        time.sleep(0.1)
    return False


@pytest.mark.integration
def test_a_viewer_without_the_token_changes_nothing_with_it_the_view(served):
    r = served.client.post("/api/scene", json={"car": CAR, "deflection_scale": 200})
    assert r.status_code == 200
    viewer = ViserClient(served.viser_port)
    try:
        viewer.register()
        viewer.pump(3.0)
        assert "Deflection x" in viewer.gui and "Source" in viewer.gui, viewer.gui.keys()
        viewer.set("Deflection x", 3.0)
        viewer.set("Source", "playback")
        assert not wait_scale(served, 3.0, timeout_s=3.0)  # the driver would copy it
        assert scene_scale(served) == 200
        assert served.anonymous.get("/api/scene").json()["mode"] == "live"
        # the viewer's own token field: a wrong token unlocks nothing, the right one does
        assert "API token" in viewer.gui, viewer.gui.keys()
        viewer.set("API token", "not-the-token")
        viewer.set("Deflection x", 4.0)
        assert not wait_scale(served, 4.0, timeout_s=2.0)
        viewer.set("API token", TOKEN)
        # unlocked: the server empties the field, so the token does not stay on the page
        assert viewer.wait_update("API token", "value", ""), viewer.updates
        viewer.set("Deflection x", 5.0)
        assert wait_scale(served, 5.0), scene_scale(served)
    finally:
        viewer.close()
        served.client.post("/api/scene", json={"deflection_scale": 200})
