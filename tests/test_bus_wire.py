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
    payload = batch(seq=3, t0=42)
    assert payload[-5:] == struct.pack("<BI", (11 << 3) | 5, msg.crc32)  # the trailer
    assert msg.crc32 == zlib.crc32(payload[:-5])
    assert str(wire.batch_encoding()) == "application/protobuf;multi_twin.v2.SampleBatch"


def _protobuf_message(b: wire.Batch):
    """The batch as protobuf's own message, every field but the CRC set."""
    from twin.schemas.multi_twin.v2 import batch_pb2
    return batch_pb2.SampleBatch(
        kind=b.kind.code, channel_count=b.data.shape[1], sample_count=b.n,
        sequence_number=b.seq, first_sample_time_ns=b.t0_ns, sample_interval_ns=b.dt_ns,
        publish_time_ns=b.publish_ns,
        samples_f64le=np.ascontiguousarray(b.data, "<f8").tobytes(), stream=b.stream)


def _with_crc(body: bytes) -> bytes:
    return body + struct.pack("<BI", (11 << 3) | 5, zlib.crc32(body))


def _random_batches(count=60):
    rng = np.random.default_rng(7)
    for i in range(count):
        kind = list(wire.KINDS.values())[i % len(wire.KINDS)]
        n = int(rng.choice([1, 2, 10, 17, 300, wire.max_samples(kind)]))
        data = rng.standard_normal((n, len(kind.channels))) * 10.0 ** rng.integers(-300, 300)
        yield wire.Batch(kind, int(rng.integers(0, 2**32)) if i % 3 else 0,
                         int(rng.integers(-2**63, 2**63 - 10**12)), int(rng.integers(1, 10**9)),
                         data, int(rng.integers(-2**63, 2**63)) if i % 4 else 0,
                         ["", "cabin", "actuator1", "é" * 16][i % 4])


def test_our_bytes_are_protobufs_own_serialization():
    """The fixed layout encode writes by hand is byte for byte what protobuf writes for
    the same message, with the CRC trailer appended: zeros, large counts and a non-ASCII
    stream name included; protobuf reads the whole back, the CRC as field 11."""
    from twin.schemas.multi_twin.v2 import batch_pb2
    for b in _random_batches():
        body = _protobuf_message(b).SerializeToString()
        assert wire.encode(b) == _with_crc(body)
        assert batch_pb2.SampleBatch.FromString(wire.encode(b)).crc32 == zlib.crc32(body)


def test_any_field_order_and_unknown_fields_decode_the_same():
    """A writer that orders fields otherwise or adds a later field is read through
    protobuf's parser, to the same batch as the fixed layout."""
    for b in _random_batches(20):
        msg = _protobuf_message(b)
        fields = [msg.__class__(**{f.name: getattr(msg, f.name)}).SerializeToString()
                  for f, _ in msg.ListFields()]
        unknown = struct.pack("<Bd", (12 << 3) | 1, 296.15)  # a v2.1 double, field 12
        body = wire.encode(b)[:-5]
        for payload in (_with_crc(b"".join(reversed(fields))), _with_crc(body + unknown),
                        _with_crc(unknown + body)):
            got = wire.decode(payload)
            assert (got.kind, got.seq, got.t0_ns, got.dt_ns, got.publish_ns, got.stream) \
                == (b.kind, b.seq, b.t0_ns, b.dt_ns, b.publish_ns, b.stream)
            assert np.array_equal(got.data, b.data)
            assert wire.peek(payload) == wire.peek(wire.encode(b))


def test_a_crc_not_at_the_end_is_refused():
    with pytest.raises(wire.WireError, match="not the last 5 bytes"):
        wire.decode(batch() + struct.pack("<Bd", (12 << 3) | 1, 296.15))


def test_finite_check_holds_for_huge_values_and_catches_each_non_finite():
    """Values whose squares overflow are still finite; an infinity or a NaN anywhere is
    refused, named by sample and channel."""
    data = np.full((10, 6), 1e300)
    assert np.array_equal(wire.decode(wire.encode(wire.Batch(IMU, 1, 0, 1, data))).data, data)
    for bad in (np.inf, -np.inf, np.nan):
        data = np.ones((10, 6))
        data[7, 4] = bad
        with pytest.raises(wire.WireError, match="sample 7, channel gy"):
            wire.decode(wire.encode(wire.Batch(IMU, 1, 0, 1, data)))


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
    (lambda p: b"\x08\x09" + p[2:], "unknown stream kind 9"),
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


def test_a_twin_output_holds_the_prediction_then_the_residual():
    imu, residual = wire.KIND_BY_NAME["imu"], wire.KIND_BY_NAME["residual"]
    out = wire.TWIN_OUTPUT
    assert out.channels[wire.OUTPUT_PREDICTED] == tuple(f"predicted_{c}" for c in imu.channels)
    assert out.channels[wire.OUTPUT_RESIDUAL] == tuple(
        f"residual_{c}" for c in residual.channels)
    assert out.units == imu.units + residual.units
    assert wire.max_samples(out) == 6666 and wire.max_samples(wire.CAR_FRAME) == 3200
