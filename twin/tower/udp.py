"""Sensor frames as a data-acquisition unit sends them: UDP datagrams on loopback.

One datagram per stream and batch, little-endian::

    offset  size   type     field
    0       4      bytes    magic b"MTWU"
    4       1      uint8    version (1)
    5       1      uint8    stream id: 1 cabin IMU, 2 sledge IMU, 3 actuator 1, 4 actuator 2,
                            5 travel
    6       2      uint16   samples n
    8       4      uint32   frame sequence number (per stream, wraps)
    12      8      int64    sensor-clock time of the first sample, ns
    20      8      int64    sample interval, ns
    28      2      uint16   channels c
    30      8*n*c  float64  samples, row-major

The channels per stream are those of the bus schema (twin.bus.wire.KINDS).
"""

from __future__ import annotations

import struct

import numpy as np

MAGIC = b"MTWU"
VERSION = 1
HEAD = struct.Struct("<4sBBHIqqH")
STREAM_IDS = {"cabin": 1, "sledge": 2, "actuator1": 3, "actuator2": 4, "travel": 5}
STREAM_NAMES = {v: k for k, v in STREAM_IDS.items()}
MAX_DATAGRAM = 65507


class FrameError(ValueError):
    pass


def pack_frame(stream_id: int, seq: int, t0_ns: int, dt_ns: int, data: np.ndarray) -> bytes:
    data = np.ascontiguousarray(data, dtype="<f8")
    n, c = data.shape
    return HEAD.pack(MAGIC, VERSION, stream_id, n, seq & 0xFFFFFFFF, t0_ns, dt_ns, c) \
        + data.tobytes()


def unpack_frame(datagram: bytes):
    """-> (stream name, seq, t0_ns, dt_ns, data); :class:`FrameError` on a bad frame."""
    if len(datagram) < HEAD.size:
        raise FrameError(f"truncated frame: {len(datagram)} bytes")
    magic, version, sid, n, seq, t0, dt, c = HEAD.unpack_from(datagram, 0)
    if magic != MAGIC or version != VERSION:
        raise FrameError(f"not a version-{VERSION} frame (magic {magic!r}, version {version})")
    if sid not in STREAM_NAMES:
        raise FrameError(f"unknown stream id {sid}")
    if len(datagram) != HEAD.size + 8 * n * c:
        raise FrameError(f"frame of {len(datagram)} bytes for {n} x {c} samples")
    data = np.frombuffer(datagram, dtype="<f8", offset=HEAD.size).reshape(n, c)
    return STREAM_NAMES[sid], seq, t0, dt, data
