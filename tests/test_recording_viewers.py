"""A recording made by a real ``twin serve``, read the way Foxglove, Lichtblick and
PlotJuggler read it: with the official ``mcap`` reader and ``mcap-protobuf-support``'s
decoder (plus plain ``json`` for the health channel), and no project code on the reading
side."""

import json
import time
import tomllib

import numpy as np
import pytest
from server_helpers import ServedTwin

pytestmark = pytest.mark.integration

CAR = "rottweil/car1"
SENSORS = [f"multi/{CAR}/imu/cabin", f"multi/{CAR}/imu/sledge",
           f"multi/{CAR}/actuator/1/state", f"multi/{CAR}/actuator/2/state",
           f"multi/{CAR}/travel"]
TWIN = [f"twin/{CAR}/output/imu/cabin"]
HEALTH = f"twin/{CAR}/health"
RECORD_S = 4.0


@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    """(path, wall time of the start in ns) of a few seconds of the embedded emulator and
    the twin, recorded through the API."""
    data_dir = tmp_path_factory.mktemp("served")
    with ServedTwin(data_dir, viser=False) as served:
        served.wait_for_car(CAR, samples=1000)
        t_start = time.time_ns()
        r = served.client.post("/api/recordings/start", json={"name": "viewers.mcap"})
        assert r.status_code == 201, r.text
        # until RECORD_S have passed and the twin's health has been published twice
        # (every health_period_s, 1 s)
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            active = served.anonymous.get("/api/recordings/active").json()
            if active["elapsed_s"] >= RECORD_S:
                break
            time.sleep(0.2)
        summary = served.client.post("/api/recordings/stop").json()
        assert summary["dropped"] == {}, summary
        assert summary["messages"].get(HEALTH, 0) >= 2, summary
        listed = {e["name"] for e in served.anonymous.get("/api/recordings").json()}
        assert "viewers.mcap" in listed
        path = data_dir / "recordings" / "viewers.mcap"
        assert path.stat().st_size == summary["size_bytes"]
    return path, t_start


def test_every_channel_decodes_to_plottable_samples(recording):
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory
    path, t_start = recording
    series: dict[str, list] = {}
    health = []
    dts: dict[str, int] = {}  # the stream's dt, as its channel states it
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        topics = {c.topic: c for c in reader.get_summary().channels.values()}
        assert set(SENSORS + TWIN + [HEALTH]) <= set(topics), sorted(topics)
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            if channel.message_encoding == "json":
                assert schema.encoding == "jsonschema"
                doc = json.loads(message.data)
                props = json.loads(schema.data)["properties"]
                assert set(doc) <= set(props)
                health.append((message.log_time, doc))
                continue
            assert channel.message_encoding == "protobuf" and schema.encoding == "protobuf"
        for _schema, channel, message, decoded in reader.iter_decoded_messages(
                topics=SENSORS + TWIN, log_time_order=False):
            fields = {fd.name: v for fd, v in decoded.ListFields()}
            # every field a number per message: a plottable time series
            assert all(isinstance(v, (int, float)) and not isinstance(v, bool)
                       for v in fields.values()), fields
            series.setdefault(channel.topic, []).append(
                (message.log_time, message.publish_time, fields))
            dts[channel.topic] = int(channel.metadata["sample_interval_ns"])
    now = time.time_ns()
    for topic in SENSORS + TWIN:
        rows = series[topic]
        # the twin's outputs lag the sensors and start after its warm-up
        assert len(rows) >= 1000 * (RECORD_S - 1 if topic in SENSORS else 1), (topic,
                                                                               len(rows))
        log_t = np.array([r[0] for r in rows], dtype=np.int64)
        pub_t = np.array([r[1] for r in rows], dtype=np.int64)
        sensor_t = np.array([r[2]["sensor_time_ns"] for r in rows], dtype=np.int64)
        # Unix epoch, within minutes of now, increasing per channel
        assert t_start - 120e9 < log_t.min() and log_t.max() < now + 120e9, topic
        assert t_start - 120e9 < pub_t.min() and pub_t.max() < now + 120e9, topic
        assert (np.diff(log_t) > 0).all(), topic
        # one offset per stream: the spacing is the sensor's, the stream's dt (1 kHz on
        # a sensor clock with its drift), a gap a whole number of them
        assert len(np.unique(log_t - sensor_t)) == 1, topic
        steps, dt = np.diff(log_t), dts[topic]
        assert abs(dt - 1_000_000) < 100, (topic, dt)
        assert np.median(steps) == dt and (steps % dt == 0).all(), topic
        for name in rows[0][2]:
            assert name == "sensor_time_ns" or name.split("_")[-1] in (
                "s2", "s", "N", "A", "V", "m"), name  # the unit in the name
    assert len(health) >= 2
    assert all(t_start - 120e9 < t < now + 120e9 for t, _ in health)
    assert all(isinstance(d["lag_s"], float) and d["car"] == f"multi/{CAR}" for _, d in health)


def test_zstd_chunks_of_a_sensible_size(recording):
    from mcap.reader import make_reader
    path, _ = recording
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert {c.compression for c in chunks} == {"zstd"}
    sizes = [c.uncompressed_size for c in chunks]
    # closed by size (1 MiB) or by the 1 s timer: ~0.5 MB of 7 streams at 1 kHz
    assert all(100_000 < s <= 1024 * 1024 for s in sizes[:-1]), sizes
    ratio = sum(c.compressed_size for c in chunks) / sum(sizes)
    print(f"\n{len(chunks)} chunks, uncompressed {min(sizes)}..{max(sizes)} bytes, "
          f"compressed to {ratio:.2f}")
    assert ratio < 0.9


def test_parameter_set_and_scenario_are_in_the_file(recording):
    from mcap.reader import make_reader
    path, _ = recording
    with open(path, "rb") as f:
        reader = make_reader(f)
        att = {a.name: a for a in reader.iter_attachments()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert att["params.toml"].media_type == "application/toml"
    params = tomllib.loads(att["params.toml"].data.decode())
    assert params["gravity"]["g_m_per_s2"] > 9
    scenario = tomllib.loads(att["scenario.toml"].data.decode())
    assert scenario["name"].startswith("standstill")
    assert meta["multi-twin.recording"]["recorder"] == "twin serve"
    assert meta["multi-twin.recording"]["scenario"] == "standstill"
    assert set(meta["multi-twin.context"]) == {"params.toml", "scenario.toml"}
