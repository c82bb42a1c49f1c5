"""MCAP files: byte-identical round trip, third-party reading, recovery, bad files."""

import json
import struct
import subprocess
import sys
import zlib

import numpy as np
import pytest

from twin.bus import wire
from twin.errors import InputError
from twin.record import mcap_io

KEYS = {"multi/rottweil/car1/imu/cabin": "imu", "multi/rottweil/car1/imu/sledge": "imu",
        "multi/rottweil/car1/actuator/1/state": "actuator_state",
        "multi/rottweil/car1/travel": "travel"}


def synthetic(path, batches=50, flush_interval_s=0.1, seed=1):
    """Write a recording of 4 streams at 1 kHz in batches of 10; return the payloads."""
    rng = np.random.default_rng(seed)
    w = mcap_io.RecordingWriter(path, flush_interval_s=flush_interval_s)
    sent = []
    for seq in range(batches):
        for key, kind_name in KEYS.items():
            kind = wire.KIND_BY_NAME[kind_name]
            b = wire.Batch(kind, seq, 1_000_000_000 + seq * 10_000_000, 1_000_000,
                           rng.normal(size=(10, len(kind.channels))),
                           1_700_000_000_000_000_000 + seq * 10_000_000)
            payload = wire.encode(b)
            w.add(key, payload, b, now_s=seq * 0.01)
            sent.append((key, payload))
    w.close()
    return sent


def test_round_trip_byte_identical(tmp_path):
    path = tmp_path / "r.mcap"
    sent = synthetic(path)
    rec = mcap_io.read_recording(path)
    assert not rec.recovered and rec.lost_bytes == 0
    assert [(m.key, m.data) for m in rec.messages] == sent
    first = wire.decode(sent[0][1])
    assert rec.messages[0].log_time_ns == first.t0_ns
    assert rec.messages[0].publish_time_ns == first.publish_ns
    assert rec.messages[4].sequence == 1
    # Chunks close on the 0.1 s timer: 50 batches at 10 ms -> about 5 chunks.
    assert 4 <= rec.chunks <= 7


def test_third_party_reads_with_plain_mcap(tmp_path):
    """Decode a batch from the schema record and channel metadata alone (no twin code)."""
    from mcap.reader import make_reader
    path = tmp_path / "r.mcap"
    sent = synthetic(path, batches=5)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary.statistics.message_count == len(sent)
        got = []
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            meta = channel.metadata
            assert meta["key"] == channel.topic
            assert channel.message_encoding == f"application/octet-stream;{meta['schema']}"
            assert schema.name == meta["schema"] and meta["version"] == "1"
            doc = json.loads(schema.data)
            head = {fld["name"]: fld for fld in doc["header"]}
            fmt = {"bytes": "4s", "uint8": "B", "uint16": "H", "uint32": "I", "int64": "q"}
            vals = {n: struct.unpack_from("<" + fmt[fld["type"]], message.data,
                                          fld["offset"])[0] for n, fld in head.items()}
            nch = len(meta["channels"].split(","))
            assert vals["magic"] == b"MTWB" and vals["channels"] == nch
            assert vals["t0_ns"] == message.log_time
            assert vals["publish_ns"] == message.publish_time
            n = vals["samples"]
            rows = np.frombuffer(message.data, "<f8", n * nch, doc["samples"]["offset"])
            (crc,) = struct.unpack_from("<I", message.data, len(message.data) - 4)
            assert crc == zlib.crc32(message.data[:-4])
            ref = wire.decode(message.data)
            np.testing.assert_array_equal(rows.reshape(n, nch), ref.data)
            got.append((channel.topic, bytes(message.data)))
    assert got == sent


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
    assert rec.torn_messages <= lost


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


def test_cli_info_json(tmp_path):
    path = tmp_path / "r.mcap"
    synthetic(path, batches=20)
    r = subprocess.run([sys.executable, "-m", "twin.cli", "recording", "info", str(path),
                        "--json"], capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    d = json.loads(r.stdout)
    assert d["messages"] == 80 and not d["recovered"]
    assert {c["key"]: c["messages"] for c in d["channels"]} == {k: 20 for k in KEYS}
    assert d["publish_time_span_s"] == pytest.approx(0.19)
