"""The wire format and the stream guard: every bad message is refused and counted."""

import struct
import zlib

import numpy as np
import pytest

from twin.bus import wire
from twin.bus.stream import DropLog, StreamGuard

IMU = wire.KIND_BY_NAME["imu"]


def batch(seq=0, t0=1_000_000, n=10, value=0.5):
    data = np.full((n, 6), value)
    return wire.encode(wire.Batch(IMU, seq, t0, 1_000_000, data, 123))


def test_round_trip_is_exact():
    data = np.random.default_rng(1).standard_normal((10, 6))
    b = wire.decode(wire.encode(wire.Batch(IMU, 7, 5_000, 1_000_000, data, 99)))
    assert b.seq == 7 and b.t0_ns == 5_000 and b.dt_ns == 1_000_000 and b.publish_ns == 99
    assert np.array_equal(b.data, data)


def v1_payload(seq=0, t0=1_000_000, value=0.5, version=1):
    """A batch in the version-1 layout (README), as recordings made before v2 hold."""
    data = np.full((10, 6), value)
    body = struct.pack("<4sBBHIIqqq", b"MTWB", version, 1, 6, 10, seq, t0, 1_000_000, 123) \
        + data.astype("<f8").tobytes()
    return body + struct.pack("<I", zlib.crc32(body))


def test_payload_is_the_schema_message():
    """The bytes are a multi_twin.v2.SampleBatch, its CRC the one batch.proto defines."""
    from twin.schemas.multi_twin.v2 import batch_pb2
    msg = batch_pb2.SampleBatch.FromString(batch(seq=3, t0=42))
    assert (msg.kind, msg.channel_count, msg.sample_count, msg.sequence_number,
            msg.first_sample_time_ns, msg.sample_interval_ns, msg.publish_time_ns) == \
        (batch_pb2.STREAM_KIND_IMU, 6, 10, 3, 42, 1_000_000, 123)
    assert np.array_equal(np.frombuffer(msg.samples_f64le, "<f8"), np.full(60, 0.5))
    head = struct.pack("<IIIIqqq", 1, 6, 10, 3, 42, 1_000_000, 123)
    assert msg.crc32 == zlib.crc32(head + msg.samples_f64le)
    assert str(wire.encoding_for(IMU)) == "application/protobuf;multi_twin.v2.SampleBatch"


def test_kinds_are_the_schema_enum():
    from twin.schemas.multi_twin.v2 import batch_pb2
    values = {v.number: v.name for v in batch_pb2.StreamKind.DESCRIPTOR.values if v.number}
    assert {c: f"STREAM_KIND_{k.name.upper()}" for c, k in wire.KINDS.items()} == values


def test_version_1_batches_still_decode():
    b = wire.decode(v1_payload(seq=9, t0=77))
    assert (b.kind, b.seq, b.t0_ns, b.dt_ns, b.publish_ns) == (IMU, 9, 77, 1_000_000, 123)
    assert np.array_equal(b.data, np.full((10, 6), 0.5))
    assert wire.peek(v1_payload(seq=9, t0=77)) == (1, 10, 9, 77, 1_000_000, 123)
    with pytest.raises(wire.WireError, match="schema version 2"):
        wire.decode(v1_payload(version=2))
    with pytest.raises(wire.WireError, match="CRC"):
        p = v1_payload()
        wire.decode(p[:50] + bytes([p[50] ^ 1]) + p[51:])


def test_peek_reads_the_fields_or_says_none():
    assert wire.peek(batch(seq=4, t0=9)) == (1, 10, 4, 9, 1_000_000, 123)
    for other in (b'{"cars": {}}', b"abort", b"reset", b"", b"MTW"):
        assert wire.peek(other) is None, other


def _flip_sample_bit(p):
    i = p.index(np.full(1, 0.5).tobytes()) + 3  # inside the first sample's bytes
    return p[:i] + bytes([p[i] ^ 1]) + p[i + 1:]


@pytest.mark.parametrize("mutate, word", [
    (lambda p: p[:30], "truncated"),
    (lambda p: p[:-9], "truncated"),
    (lambda p: b"", "truncated"),
    (lambda p: p + b"\0" * 16, "oversized"),
    (lambda p: p + bytes(wire.MAX_PAYLOAD_BYTES), "oversized"),
    (_flip_sample_bit, "CRC"),
    (lambda p: p[:-5], "no CRC"),
    (lambda p: b"\x08\x07" + p[2:], "unknown stream kind 7"),
    (lambda p: b"\x08\x02" + p[2:], "channels"),
    (lambda p: b"XXXX" + p[4:], "not a multi_twin.v2.SampleBatch"),
    (lambda p: b"MTWX" + p[4:], "magic"),
])
def test_bad_payloads_say_what(mutate, word):
    with pytest.raises(wire.WireError, match=word):
        wire.decode(mutate(batch()))


def test_nan_is_refused():
    with pytest.raises(wire.WireError, match="non-finite"):
        wire.decode(batch(value=np.nan))


def test_guard_counts_each_fault_once_logged(caplog):
    drops = DropLog()
    g = StreamGuard("multi/t/c/imu/cabin", drops, IMU)
    assert g.check(batch(0, 0)) is not None
    assert g.check(batch(0, 0)) is None                    # duplicate
    assert g.check(batch(1, -5_000_000)) is None           # time backwards
    assert g.check(batch(4, 40_000_000)) is not None       # gap of 3 batches, passed on
    assert g.check(batch(9, 90_000_000)[:30]) is None   # truncated
    assert g.check(batch(5, 50_000_000, value=np.inf)) is None
    counts = drops.as_dict()["multi/t/c/imu/cabin"]
    assert counts["duplicate"] == 1 and counts["time backwards"] == 1
    assert counts["gap"] == 3 and counts["malformed (truncated)"] == 1
    assert counts["malformed (non-finite)"] == 1
    g.check(batch(9, 90_000_000)[:30])
    assert drops.as_dict()["multi/t/c/imu/cabin"]["malformed (truncated)"] == 2
    assert sum("truncated" in r.message for r in caplog.records) == 1
