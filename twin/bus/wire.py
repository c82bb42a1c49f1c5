"""The versioned binary wire format for timestamped sample batches.

Every message on the bus (and every MCAP record) is one batch: a fixed 40-byte header,
the samples as little-endian float64 rows, and a CRC-32. A hardware bridge can be
written from this table alone::

    offset  size  type     field
    0       4     bytes    magic b"MTWB"
    4       1     uint8    version (1)
    5       1     uint8    stream kind (see KINDS: 1 imu, 2 actuator state, ...)
    6       2     uint16   channels per sample
    8       4     uint32   samples in this batch
    12      4     uint32   batch sequence number (per publisher and key, wraps)
    16      8     int64    sensor-clock time of the first sample, ns
    24      8     int64    sample interval, ns (> 0)
    32      8     int64    publish time on the publisher's clock, ns
    40      8*N*C float64  samples, row-major (sample by sample)
    end-4   4     uint32   CRC-32 (zlib) of all bytes before it

All integers little-endian. Sample k of a batch was taken at t0 + k * dt on the
sensor's clock. The zenoh encoding names the schema and version, for example
``application/octet-stream;multi.imu.v1``.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass

import numpy as np

MAGIC = b"MTWB"
VERSION = 1
HEADER = struct.Struct("<4sBBHIIqqq")
HEADER_SIZE = HEADER.size  # 40
CRC_SIZE = 4
MAX_SAMPLES = 10_000
MAX_CHANNELS = 64
MAX_PAYLOAD_BYTES = HEADER_SIZE + 8 * MAX_SAMPLES * 8 + CRC_SIZE


@dataclass(frozen=True)
class Kind:
    code: int
    name: str
    channels: tuple[str, ...]
    units: tuple[str, ...]

    @property
    def schema(self) -> str:
        return f"multi.{self.name}.v{VERSION}"


KINDS = {k.code: k for k in (
    Kind(1, "imu", ("ax", "ay", "az", "gx", "gy", "gz"),
         ("m/s^2", "m/s^2", "m/s^2", "rad/s", "rad/s", "rad/s")),
    Kind(2, "actuator_state", ("force", "i_q", "i_d", "u_q", "u_d"),
         ("N", "A", "A", "V", "V")),
    Kind(3, "actuator_command", ("force",), ("N",)),
    Kind(4, "travel", ("s", "v", "a"), ("m", "m/s", "m/s^2")),
    Kind(5, "residual", ("ax", "ay", "az", "gx", "gy", "gz"),
         ("m/s^2", "m/s^2", "m/s^2", "rad/s", "rad/s", "rad/s")),
)}
KIND_BY_NAME = {k.name: k for k in KINDS.values()}


class WireError(ValueError):
    """A payload that is not a valid batch; the message says what and where."""


@dataclass
class Batch:
    """One batch of samples: ``data`` has shape (samples, channels)."""

    kind: Kind
    seq: int
    t0_ns: int
    dt_ns: int
    data: np.ndarray
    publish_ns: int = 0

    @property
    def n(self) -> int:
        return self.data.shape[0]

    def times_ns(self) -> np.ndarray:
        return self.t0_ns + self.dt_ns * np.arange(self.n, dtype=np.int64)

    @property
    def t_end_ns(self) -> int:
        return self.t0_ns + self.dt_ns * (self.n - 1)


def encode(batch: Batch) -> bytes:
    data = np.ascontiguousarray(batch.data, dtype="<f8")
    if data.ndim != 2 or data.shape[1] != len(batch.kind.channels):
        raise WireError(f"{batch.kind.name}: data shape {data.shape}, "
                        f"need (n, {len(batch.kind.channels)})")
    if not 0 < data.shape[0] <= MAX_SAMPLES:
        raise WireError(f"{batch.kind.name}: {data.shape[0]} samples (1..{MAX_SAMPLES})")
    if batch.dt_ns <= 0:
        raise WireError(f"{batch.kind.name}: sample interval {batch.dt_ns} ns must be > 0")
    head = HEADER.pack(MAGIC, VERSION, batch.kind.code, data.shape[1], data.shape[0],
                       batch.seq & 0xFFFFFFFF, batch.t0_ns, batch.dt_ns, batch.publish_ns)
    body = head + data.tobytes()
    return body + struct.pack("<I", zlib.crc32(body))


def decode(payload: bytes | memoryview, expect_kind: Kind | None = None) -> Batch:
    """Parse and check one batch; raise :class:`WireError` saying what is wrong."""
    size = len(payload)
    if size < HEADER_SIZE + CRC_SIZE:
        raise WireError(f"truncated: {size} bytes, a batch has at least "
                        f"{HEADER_SIZE + CRC_SIZE}")
    if size > MAX_PAYLOAD_BYTES:
        raise WireError(f"oversized: {size} bytes > {MAX_PAYLOAD_BYTES}")
    payload = bytes(payload)
    magic, version, code, nch, n, seq, t0, dt, pub = HEADER.unpack_from(payload, 0)
    if magic != MAGIC:
        raise WireError(f"bad magic {magic!r} (not a {MAGIC!r} batch)")
    if version != VERSION:
        raise WireError(f"schema version {version}, this twin reads version {VERSION}")
    kind = KINDS.get(code)
    if kind is None:
        raise WireError(f"unknown stream kind {code}")
    if expect_kind is not None and kind.code != expect_kind.code:
        raise WireError(f"stream kind {kind.name}, expected {expect_kind.name}")
    if nch != len(kind.channels):
        raise WireError(f"{kind.name}: {nch} channels, the schema has {len(kind.channels)}")
    expected = HEADER_SIZE + 8 * n * nch + CRC_SIZE
    if size != expected:
        raise WireError(f"{kind.name}: {size} bytes for {n} samples x {nch} channels "
                        f"(need {expected}: {'truncated' if size < expected else 'oversized'})")
    (crc,) = struct.unpack_from("<I", payload, size - CRC_SIZE)
    if crc != zlib.crc32(payload[:size - CRC_SIZE]):
        raise WireError(f"{kind.name}: CRC mismatch (corrupted payload)")
    if n == 0 or dt <= 0:
        raise WireError(f"{kind.name}: {n} samples with interval {dt} ns")
    data = np.frombuffer(payload, dtype="<f8", count=n * nch, offset=HEADER_SIZE)
    data = data.reshape(n, nch).astype(np.float64)
    if not np.isfinite(data).all():
        r, c = np.argwhere(~np.isfinite(data))[0]
        raise WireError(f"{kind.name}: non-finite value in sample {r}, channel "
                        f"{kind.channels[c]} (seq {seq})")
    return Batch(kind, seq, t0, dt, data, pub)


def encoding_for(kind: Kind):
    """The zenoh encoding that names the schema and version."""
    import zenoh
    return zenoh.Encoding.APPLICATION_OCTET_STREAM.with_schema(kind.schema)
