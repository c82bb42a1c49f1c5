"""MCAP files (format v2): round trip of the batches, third-party reading with the
official protobuf decoder, the per-sample encoder against protobuf's own, recovery, bad
files, and format v1 files written by the code before it."""

import json
import struct
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest

from twin import params as params_mod
from twin.bus import wire
from twin.errors import InputError
from twin.record import context, mcap_io, samples

KEYS = {"multi/rottweil/car1/imu/cabin": "imu", "multi/rottweil/car1/imu/sledge": "imu",
        "multi/rottweil/car1/actuator/1/state": "actuator_state",
        "multi/rottweil/car1/travel": "travel"}
V1_FILE = Path(__file__).parent / "data" / "recording_v1.mcap"


def synthetic(path, batches=50, flush_interval_s=0.1, seed=1, **writer_opts):
    """Write a recording of 4 streams at 1 kHz in batches of 10; return the payloads."""
    rng = np.random.default_rng(seed)
    t0_pub = time.time_ns()  # published now: the test reading it checks the Unix clock
    w = mcap_io.RecordingWriter(path, flush_interval_s=flush_interval_s, **writer_opts)
    sent = []
    for seq in range(batches):
        for key, kind_name in KEYS.items():
            kind = wire.KIND_BY_NAME[kind_name]
            b = wire.Batch(kind, seq, 1_000_000_000 + seq * 10_000_000, 1_000_000,
                           rng.normal(size=(10, len(kind.channels))),
                           t0_pub + seq * 10_000_000)
            w.add(key, b, received_ns=b.publish_ns + 500_000, now_s=seq * 0.01)
            sent.append((key, wire.encode(b)))
    w.close()
    return sent


def test_round_trip_batches_and_unix_times(tmp_path):
    path = tmp_path / "r.mcap"
    sent = synthetic(path)
    rec = mcap_io.read_recording(path)
    assert not rec.recovered and rec.lost_bytes == 0 and rec.format == "2"
    assert [(m.key, m.data) for m in rec.messages] == sent
    assert rec.mcap_messages == 10 * len(sent)
    first = wire.decode(sent[0][1])
    # offset fixed at the first batch: receipt minus its newest sample
    offset = first.publish_ns + 500_000 - first.t_end_ns
    assert rec.messages[0].log_time_ns == first.t0_ns + offset
    assert rec.messages[0].publish_time_ns == first.publish_ns
    assert rec.messages[4].sequence == 1 and rec.messages[4].batch.seq == 1
    # Chunks close on the 0.1 s timer: 50 batches at 10 ms -> about 5 chunks.
    assert 4 <= rec.chunks <= 7


@pytest.mark.parametrize("kind", list(wire.KINDS.values()), ids=lambda k: k.name)
def test_per_sample_encoder_is_protobufs_own(kind):
    """The numpy encoder writes, byte for byte, what SerializeToString writes, for
    ordinary values, zeros, -0.0, infinities and extreme times; both parsers agree."""
    rng = np.random.default_rng(kind.code)
    n = 40
    data = rng.normal(size=(n, len(kind.channels))) * 10.0 ** rng.integers(-300, 300, (n, 1))
    data[0] = 0.0
    data[1] = -0.0
    data[2, 0], data[3, -1] = np.inf, -np.inf
    times = rng.integers(-2**62, 2**62, n)
    times[:3] = (0, -1, 2**63 - 1)
    rows = samples.encode_samples(times, data)
    cls = samples.message_class(kind)
    names = samples.field_names(kind)
    for i in range(n):
        msg = cls(sensor_time_ns=int(times[i]), **dict(zip(names, data[i].tolist(),
                                                           strict=True)))
        assert rows[i].tobytes() == msg.SerializeToString(), i
        t, v = samples.parse_message(rows[i].tobytes(), kind)
        assert t == times[i]
        np.testing.assert_array_equal(v, data[i])
    t, v = samples.decode_samples(rows, kind)
    np.testing.assert_array_equal(t, times)
    np.testing.assert_array_equal(v, data)
    assert rows.shape == (n, samples.message_size(kind))


def test_proto_messages_follow_the_wire_kinds():
    """samples.proto has one message per kind: the time, then the channels in order,
    units in the names."""
    for kind in wire.KINDS.values():
        desc = samples.message_class(kind).DESCRIPTOR
        assert desc.full_name == samples.full_name(kind)
        assert [(f.name, f.number) for f in desc.fields] == \
            [(n, i + 1) for i, n in enumerate(["sensor_time_ns", *samples.field_names(kind)])]


def test_official_reader_decodes_every_sample(tmp_path):
    """The reading side uses only mcap and mcap-protobuf-support."""
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory
    path = tmp_path / "r.mcap"
    sent = synthetic(path, batches=5)
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        assert summary.statistics.message_count == 10 * len(sent)
        assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
        per_topic: dict[str, list] = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages(
                log_time_order=False):
            assert schema.encoding == "protobuf" and channel.message_encoding == "protobuf"
            fields = {fd.name: v for fd, v in decoded.ListFields()}
            assert all(isinstance(v, (int, float)) for v in fields.values())
            per_topic.setdefault(channel.topic, []).append(
                (message.log_time, fields.pop("sensor_time_ns"), list(fields.values())))
    assert set(per_topic) == set(KEYS)
    for key, rows in per_topic.items():
        log_t = np.array([r[0] for r in rows])
        sensor_t = np.array([r[1] for r in rows])
        assert (np.diff(log_t) == 1_000_000).all()  # 1 kHz, evenly spaced
        assert len(set(log_t - sensor_t)) == 1  # one offset per stream
        assert abs(log_t[0] - time.time_ns()) < 600e9
        got = np.array([r[2] for r in rows])
        want = np.concatenate([wire.decode(p).data for k, p in sent if k == key])
        np.testing.assert_array_equal(got, want)


def test_parameters_and_scenario_are_attached(tmp_path):
    from mcap.reader import make_reader
    params = params_mod.load()
    path = tmp_path / "r.mcap"
    synthetic(path, batches=2, attachments=context.run_attachments(params, "standstill"),
              info={"scenario": "standstill"})
    with open(path, "rb") as f:
        reader = make_reader(f)
        att = {a.name: a for a in reader.iter_attachments()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert att["params.toml"].media_type == "application/toml"
    back = params_mod.from_tree(tomllib.loads(att["params.toml"].data.decode()))
    assert back.values == params.values
    scenario = tomllib.loads(att["scenario.toml"].data.decode())
    assert scenario["name"].startswith("standstill") and scenario["ride"]["trips"] == []
    assert meta["multi-twin.context"] == {"params.toml": "application/toml",
                                          "scenario.toml": "application/toml"}
    assert meta["multi-twin.recording"]["scenario"] == "standstill"
    assert meta["multi-twin.recording"]["format"] == "2"
    rec = mcap_io.read_recording(path)
    assert set(rec.attachments) == {"params.toml", "scenario.toml"}


def test_health_is_a_json_channel(tmp_path):
    from mcap.reader import make_reader
    path = tmp_path / "h.mcap"
    w = mcap_io.RecordingWriter(path)
    for k in range(3):
        w.add_json("twin/rottweil/car1/health", {"car": "multi/rottweil/car1", "lag_s": k,
                                                 "status": "running"})
    w.close()
    with open(path, "rb") as f:
        msgs = list(make_reader(f).iter_messages())
    assert [json.loads(m.data)["lag_s"] for _, _, m in msgs] == [0, 1, 2]
    schema, channel, _ = msgs[0]
    assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
    assert json.loads(schema.data)["properties"]["lag_s"]["type"] == "number"
    rec = mcap_io.read_recording(path)
    assert [m.doc["lag_s"] for m in rec.messages] == [0, 1, 2]
    assert all(m.batch is None for m in rec.messages)


def test_chunks_hold_whole_batches_of_about_the_chunk_size(tmp_path):
    from mcap.reader import make_reader
    path = tmp_path / "r.mcap"
    sent = synthetic(path, batches=600, flush_interval_s=1e9, chunk_size_bytes=100_000)
    with open(path, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    sizes = [c.uncompressed_size for c in chunks]
    assert len(chunks) > 10 and max(sizes) <= 100_000 and min(sizes[:-1]) > 95_000
    assert [(m.key, m.data) for m in mcap_io.read_recording(path).messages] == sent


def test_truncated_file_recovers_all_but_last_chunk(tmp_path):
    path = tmp_path / "r.mcap"
    sent = synthetic(path, batches=50)
    full = path.read_bytes()
    finished = mcap_io.read_recording(path)
    # Cut inside the last data chunk: find the start of the last chunk record.
    pos, starts = 8, []
    while pos < len(full) - 8:
        op, length = struct.unpack_from("<BQ", full, pos)
        if op == 0x06:
            starts.append(pos)
        if op == 0x0F:  # DataEnd: the data section stops here
            break
        pos += 9 + length
    last = starts[-1]
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(full[:last + 200])
    rec = mcap_io.read_recording(cut)
    assert rec.recovered and rec.lost_bytes >= 200
    assert rec.chunks == finished.chunks - 1
    n = len(rec.messages)
    assert [(m.key, m.data) for m in rec.messages] == sent[:n]
    lost = len(sent) - n
    assert 0 < lost <= 4 * 12  # at most the last chunk: 0.1 s of 4 x 100 messages/s


def test_bad_files_are_input_errors(tmp_path):
    text = tmp_path / "notes.mcap"
    text.write_text("t,ax\n0,1\n")
    with pytest.raises(InputError, match="not an MCAP file"):
        mcap_io.read_recording(text)
    path = tmp_path / "r.mcap"
    synthetic(path, batches=3)
    short = tmp_path / "short.mcap"
    short.write_bytes(path.read_bytes()[:30])
    with pytest.raises(InputError, match="truncated"):
        mcap_io.read_recording(short)
    with pytest.raises(InputError, match="cannot read"):
        mcap_io.read_recording(tmp_path / "missing.mcap")
    flipped = bytearray(path.read_bytes())
    flipped[len(flipped) // 3] ^= 0xFF  # inside the compressed chunk of a finished file
    bad = tmp_path / "flipped.mcap"
    bad.write_bytes(bytes(flipped))
    with pytest.raises(InputError, match="flipped.mcap"):
        mcap_io.read_recording(bad)


@pytest.mark.integration
@pytest.mark.parametrize("which", ["text", "short"])
def test_cli_bad_file_exit_2_one_line(tmp_path, which):
    bad = tmp_path / "bad.mcap"
    if which == "text":
        bad.write_text("hello\n")
    else:
        good = tmp_path / "r.mcap"
        synthetic(good, batches=3)
        bad.write_bytes(good.read_bytes()[:100])
    for argv in (["recording", "info", str(bad)], ["replay", str(bad), "--wait", "0"]):
        r = subprocess.run([sys.executable, "-m", "twin.cli", *argv], capture_output=True,
                           text=True, timeout=30)
        assert r.returncode == 2, r.stderr
        assert r.stdout == "" and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert r.stderr.startswith("twin: error: ")


@pytest.mark.integration
def test_cli_info_json(tmp_path):
    path = tmp_path / "r.mcap"
    synthetic(path, batches=20)
    r = subprocess.run([sys.executable, "-m", "twin.cli", "recording", "info", str(path),
                        "--json"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["messages"] == 80 and d["mcap_messages"] == 800 and not d["recovered"]
    assert d["format"] == "2"
    assert {c["key"]: c["messages"] for c in d["channels"]} == {k: 20 for k in KEYS}
    assert d["publish_time_span_s"] == pytest.approx(0.19)


# ---- format v1 ----------------------------------------------------------------------------
# tests/data/recording_v1.mcap was written by the code at b4124ec (format v1: whole wire
# batches, the MTWB layout): 3 batches of 4 samples at 1 kHz on three keys, sample values
# arange(4 * channels) + 100 seq + 10 j (j: the key's place below), seq from 0, t0 1 s +
# 4 ms seq, publish time 1.7e18 ns + 4 ms seq + j.
V1_KEYS = {"multi/rottweil/car1/imu/cabin": "imu",
           "multi/rottweil/car1/actuator/1/state": "actuator_state",
           "twin/rottweil/car1/residual/imu/cabin": "residual"}


def test_v1_recording_still_reads():
    rec = mcap_io.read_recording(V1_FILE)
    assert rec.format == "1" and not rec.recovered
    assert [m.key for m in rec.messages] == list(V1_KEYS) * 3
    for i, m in enumerate(rec.messages):
        seq, j = divmod(i, 3)
        kind = wire.KIND_BY_NAME[V1_KEYS[m.key]]
        b = m.batch
        assert b.kind == kind and b.seq == seq == m.sequence and b.dt_ns == 1_000_000
        assert b.t0_ns == 1_000_000_000 + seq * 4_000_000 == m.log_time_ns
        assert b.publish_ns == 1_700_000_000_000_000_000 + seq * 4_000_000 + j
        np.testing.assert_array_equal(
            b.data, np.arange(4 * len(kind.channels)).reshape(4, -1) + 100 * seq + 10 * j)
        assert m.data[:4] == b"MTWB"  # as recorded
    assert rec.channel("multi/rottweil/car1/imu/cabin").kind.name == "imu"


@pytest.mark.integration
def test_v1_recording_through_every_command(tmp_path):
    from twin.record import replayer
    plan = replayer.plan(mcap_io.read_recording(V1_FILE), ["multi/**"])
    assert len(plan.messages) == 6 and plan.basis == "publish_time"
    assert wire.decode(plan.payloads[0]).t0_ns == 1_000_000_000
    for argv in (["recording", "info", str(V1_FILE), "--json"],
                 ["recording", "export", str(V1_FILE), str(tmp_path / "v1.csv"), "--json"]):
        r = subprocess.run([sys.executable, "-m", "twin.cli", *argv], capture_output=True,
                           text=True, timeout=30)
        assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["rows"] == 12


def test_batch_append_writes_what_add_message_writes():
    """The writer's one-piece append of a batch's messages (records, message index,
    statistics) gives the same file, byte for byte, as mcap's add_message per sample."""
    import io
    from types import SimpleNamespace

    from mcap.writer import CompressionType, Writer

    from twin.record.mcap_write import append_messages
    kind = wire.KIND_BY_NAME["actuator_state"]
    rng = np.random.default_rng(4)

    def write(fast: bool) -> bytes:
        buf = io.BytesIO()
        w = Writer(buf, chunk_size=1 << 62, compression=CompressionType.ZSTD)
        w.start(profile="", library="test")
        sid = w.register_schema(samples.full_name(kind), "protobuf",
                                samples.file_descriptor_set())
        cids = [w.register_channel(f"k{i}", "protobuf", sid) for i in range(2)]
        target = w if fast else SimpleNamespace(add_message=w.add_message)
        for seq in range(30):
            for cid in cids:
                times = 10**9 + seq * 10**7 + cid + np.arange(10) * 10**6
                rows = samples.encode_samples(times, rng.normal(size=(10, 5)))
                append_messages(target, cid, times + 17 * 10**17, 17 * 10**17 + seq, seq,
                                rows)
            if seq % 7 == 6:
                w.flush()
        w.finish()
        return buf.getvalue()

    state = rng.bit_generator.state
    fast = write(True)
    rng.bit_generator.state = state
    assert fast == write(False)
