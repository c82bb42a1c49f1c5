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


def test_header_is_the_documented_layout():
    """A bridge written from the README table alone reads the same fields."""
    payload = batch(seq=3, t0=42)
    magic, version, kind, nch, n, seq, t0, dt, pub = struct.unpack_from("<4sBBHIIqqq",
                                                                       payload, 0)
    assert (magic, version, kind, nch, n, seq, t0, dt) == (b"MTWB", 1, 1, 6, 10, 3, 42,
                                                           1_000_000)
    assert struct.unpack_from("<I", payload, len(payload) - 4)[0] == \
        zlib.crc32(payload[:-4])
    assert len(payload) == 40 + 8 * 60 + 4


@pytest.mark.parametrize("mutate, word", [
    (lambda p: p[:30], "truncated"),
    (lambda p: p[:-10], "truncated"),
    (lambda p: p + b"\0" * 16, "oversized"),
    (lambda p: p[:4] + bytes([2]) + p[5:], "schema version"),
    (lambda p: p[:50] + bytes([p[50] ^ 1]) + p[51:], "CRC"),
    (lambda p: b"XXXX" + p[4:], "magic"),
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
    assert g.check(b"short") is None                       # truncated
    assert g.check(batch(5, 50_000_000, value=np.inf)) is None
    counts = drops.as_dict()["multi/t/c/imu/cabin"]
    assert counts["duplicate"] == 1 and counts["time backwards"] == 1
    assert counts["gap"] == 3 and counts["malformed (truncated)"] == 1
    assert counts["malformed (non-finite)"] == 1
    g.check(b"short")
    assert drops.as_dict()["multi/t/c/imu/cabin"]["malformed (truncated)"] == 2
    assert sum("truncated" in r.message for r in caplog.records) == 1
