"""The wire format of timestamped sample batches: protobuf ``multi_twin.v2.SampleBatch``.

Every message on the bus and every UDP datagram from the tower's data-acquisition unit
is one batch, a ``SampleBatch`` of the schema ``twin/schemas/multi_twin/v2/batch.proto``
(fields, units, the CRC and the rules of evolution are documented there; a hardware
bridge is written from that file and its test vectors, ``twin/schemas/test_vectors``).
Sample k of a batch was taken at t0 + k * dt on the sensor's clock. The zenoh encoding
names the message: ``application/protobuf;multi_twin.v2.SampleBatch``.

:func:`decode` also reads the version-1 layout that recordings made before version 2
hold (and that :func:`twin.bus.stream.StreamGuard` therefore accepts on the bus too, for
``twin replay`` of such a recording): a fixed 40-byte header starting with the magic
``b"MTWB"``, the samples as little-endian float64 rows, a CRC-32 (:data:`V1_HEADER`).
Nothing writes it any more. A version-2 batch never starts with ``b"M"`` (field 9, whose
tag is that byte, is reserved), so the first bytes tell the two apart.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from google.protobuf.message import DecodeError

from twin.schemas.multi_twin.v2 import batch_pb2

_Message = batch_pb2.SampleBatch
SCHEMA = _Message.DESCRIPTOR.full_name  # multi_twin.v2.SampleBatch
VERSION = 2

MAX_SAMPLES = 10_000
MAX_CHANNELS = 64
MAX_STREAM_CHARS = 32  # the UDP stream name ("actuator1")
# the samples of a 10000 x 8 batch and the other fields at their largest (tags, lengths,
# 10-byte varints, the stream name, the CRC)
MAX_PAYLOAD_BYTES = 8 * MAX_SAMPLES * 8 + 128 + MAX_STREAM_CHARS
# the fields the CRC covers before the samples (see batch.proto)
_CRC_HEAD = struct.Struct("<IIIIqqq")

# the version-1 layout, read only (module docstring)
MAGIC = b"MTWB"
V1_VERSION = 1
V1_HEADER = struct.Struct("<4sBBHIIqqq")  # magic, version, kind, channels, n, seq, t0, dt, pub
V1_HEADER_SIZE = V1_HEADER.size  # 40
V1_CRC_SIZE = 4
V1_MAX_PAYLOAD_BYTES = V1_HEADER_SIZE + 8 * MAX_SAMPLES * 8 + V1_CRC_SIZE
# the names twin.record.mcap_io's version-1 layout document reads
HEADER, HEADER_SIZE, CRC_SIZE = V1_HEADER, V1_HEADER_SIZE, V1_CRC_SIZE


@dataclass(frozen=True)
class Kind:
    code: int  # the schema's StreamKind value
    name: str
    channels: tuple[str, ...]
    units: tuple[str, ...]

    @property
    def schema(self) -> str:
        """The name of this kind's version-1 layout (what recordings of it name)."""
        return f"multi.{self.name}.v{V1_VERSION}"


KINDS = {k.code: k for k in (
    Kind(batch_pb2.STREAM_KIND_IMU, "imu", ("ax", "ay", "az", "gx", "gy", "gz"),
         ("m/s^2", "m/s^2", "m/s^2", "rad/s", "rad/s", "rad/s")),
    Kind(batch_pb2.STREAM_KIND_ACTUATOR_STATE, "actuator_state",
         ("force", "i_q", "i_d", "u_q", "u_d"), ("N", "A", "A", "V", "V")),
    Kind(batch_pb2.STREAM_KIND_ACTUATOR_COMMAND, "actuator_command", ("force",), ("N",)),
    Kind(batch_pb2.STREAM_KIND_TRAVEL, "travel", ("s", "v", "a"), ("m", "m/s", "m/s^2")),
    Kind(batch_pb2.STREAM_KIND_RESIDUAL, "residual", ("ax", "ay", "az", "gx", "gy", "gz"),
         ("m/s^2", "m/s^2", "m/s^2", "rad/s", "rad/s", "rad/s")),
)}
KIND_BY_NAME = {k.name: k for k in KINDS.values()}


class WireError(ValueError):
    """A payload that is not a valid batch; the message says what and where."""


@dataclass
class Batch:
    """One batch of samples: ``data`` has shape (samples, channels); ``stream`` names the
    car's sensor stream over UDP (empty on the bus)."""

    kind: Kind
    seq: int
    t0_ns: int
    dt_ns: int
    data: np.ndarray
    publish_ns: int = 0
    stream: str = ""

    @property
    def n(self) -> int:
        return self.data.shape[0]

    def times_ns(self) -> np.ndarray:
        return self.t0_ns + self.dt_ns * np.arange(self.n, dtype=np.int64)

    @property
    def t_end_ns(self) -> int:
        return self.t0_ns + self.dt_ns * (self.n - 1)


class Header(NamedTuple):
    """The fields of a batch but its samples, read without checking them."""

    kind_code: int
    n: int
    seq: int
    t0_ns: int
    dt_ns: int
    publish_ns: int


def _crc(kind: int, nch: int, n: int, seq: int, t0: int, dt: int, pub: int,
         samples: bytes, stream: str) -> int:
    crc = zlib.crc32(_CRC_HEAD.pack(kind, nch, n, seq, t0, dt, pub))
    crc = zlib.crc32(samples, crc)
    return zlib.crc32(stream.encode(), crc) if stream else crc


def encode(batch: Batch) -> bytes:
    """The serialized ``SampleBatch`` of ``batch``; :class:`WireError` if it is not one."""
    data = np.ascontiguousarray(batch.data, dtype="<f8")
    kind = batch.kind
    if data.ndim != 2 or data.shape[1] != len(kind.channels):
        raise WireError(f"{kind.name}: data shape {data.shape}, need (n, {len(kind.channels)})")
    n, nch = data.shape
    if not 0 < n <= MAX_SAMPLES:
        raise WireError(f"{kind.name}: {n} samples (1..{MAX_SAMPLES})")
    if batch.dt_ns <= 0:
        raise WireError(f"{kind.name}: sample interval {batch.dt_ns} ns must be > 0")
    if len(batch.stream) > MAX_STREAM_CHARS:
        raise WireError(f"{kind.name}: stream name of {len(batch.stream)} characters "
                        f"(at most {MAX_STREAM_CHARS})")
    seq = batch.seq & 0xFFFFFFFF
    samples = data.tobytes()
    try:
        crc = _crc(kind.code, nch, n, seq, batch.t0_ns, batch.dt_ns, batch.publish_ns,
                   samples, batch.stream)
    except struct.error:
        raise WireError(f"{kind.name}: a time past int64 ns (t0 {batch.t0_ns}, dt "
                        f"{batch.dt_ns}, publish {batch.publish_ns})") from None
    return _Message(kind=kind.code, channel_count=nch, sample_count=n, sequence_number=seq,
                    first_sample_time_ns=batch.t0_ns, sample_interval_ns=batch.dt_ns,
                    publish_time_ns=batch.publish_ns, samples_f64le=samples,
                    stream=batch.stream, crc32=crc).SerializeToString()


def decode(payload: bytes | memoryview, expect_kind: Kind | None = None) -> Batch:
    """Parse and check one batch (version 2, or the version-1 layout); raise
    :class:`WireError` saying what is wrong."""
    payload = bytes(payload)
    if payload[:1] == MAGIC[:1]:
        return _decode_v1(payload, expect_kind)
    msg = _parse(payload)
    kind = _kind_of(msg.kind, expect_kind)
    nch, n, seq = msg.channel_count, msg.sample_count, msg.sequence_number
    t0, dt, pub = msg.first_sample_time_ns, msg.sample_interval_ns, msg.publish_time_ns
    if nch != len(kind.channels):
        raise WireError(f"{kind.name}: {nch} channels, the schema has {len(kind.channels)}")
    if not 0 < n <= MAX_SAMPLES:
        raise WireError(f"{kind.name}: {n} samples (1..{MAX_SAMPLES}), seq {seq}")
    samples = msg.samples_f64le
    if len(samples) != 8 * n * nch:
        raise WireError(f"{kind.name}: {len(samples)} bytes of samples for {n} samples x "
                        f"{nch} channels (need {8 * n * nch}: "
                        f"{'truncated' if len(samples) < 8 * n * nch else 'oversized'})")
    if not msg.HasField("crc32"):
        raise WireError(f"{kind.name}: no CRC (field crc32), seq {seq}")
    if msg.crc32 != _crc(msg.kind, nch, n, seq, t0, dt, pub, samples, msg.stream):
        raise WireError(f"{kind.name}: CRC mismatch (corrupted payload), seq {seq}")
    if dt <= 0:
        raise WireError(f"{kind.name}: sample interval {dt} ns must be > 0, seq {seq}")
    data = np.frombuffer(samples, dtype="<f8").reshape(n, nch).astype(np.float64)
    _check_finite(data, kind, seq)
    return Batch(kind, seq, t0, dt, data, pub, msg.stream)


def peek(payload: bytes | memoryview) -> Header | None:
    """The fields of a batch but its samples (version 2 or 1), unchecked; None when the
    payload is no batch at all (a JSON health message, an abort). :func:`decode` checks."""
    payload = bytes(payload)
    if payload[:1] == MAGIC[:1]:
        if len(payload) < V1_HEADER_SIZE or payload[:4] != MAGIC:
            return None
        _, _, code, _, n, seq, t0, dt, pub = V1_HEADER.unpack_from(payload, 0)
        return Header(code, n, seq, t0, dt, pub)
    msg = _Message()
    try:
        msg.ParseFromString(payload)
    except DecodeError:
        return None
    if msg.kind not in KINDS or not msg.HasField("crc32"):
        return None
    return Header(msg.kind, msg.sample_count, msg.sequence_number, msg.first_sample_time_ns,
                  msg.sample_interval_ns, msg.publish_time_ns)


def encoding_for(kind: Kind):
    """The zenoh encoding: protobuf, naming the message (the same for every kind: the
    batch says its kind)."""
    import zenoh
    return zenoh.Encoding.APPLICATION_PROTOBUF.with_schema(SCHEMA)


def _parse(payload: bytes):
    if not payload:
        raise WireError("truncated: an empty payload")
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise WireError(f"oversized: {len(payload)} bytes > {MAX_PAYLOAD_BYTES}")
    msg = _Message()
    try:
        msg.ParseFromString(payload)
    except DecodeError:
        raise WireError(_why_unparsable(payload)) from None
    return msg


def _why_unparsable(payload: bytes) -> str:
    """What is wrong with bytes protobuf refused: walks the top-level fields."""
    size, pos = len(payload), 0
    while pos < size:
        start = pos
        tag, pos = _varint(payload, pos)
        if tag is None:
            return f"truncated: a field's tag at byte {start} runs past the end ({size} bytes)"
        number, wire_type = tag >> 3, tag & 7
        if number == 0 or wire_type in (3, 4, 6, 7):
            if start and _is_batch(payload[:start]):
                return (f"oversized: {size - start} bytes after a complete {SCHEMA} of "
                        f"{start} bytes")
            return f"not a {SCHEMA}: invalid field tag {tag} at byte {start}"
        if wire_type == 0:
            value, pos = _varint(payload, pos)
            end = pos if value is not None else size + 1
        else:
            end = pos + 8 if wire_type == 1 else pos + 4
            if wire_type == 2:
                length, pos = _varint(payload, pos)
                end = pos + length if length is not None else size + 1
        if end > size:
            return (f"truncated: field {number} at byte {start} runs past the end "
                    f"({size} bytes)")
        pos = end
    return f"not a {SCHEMA}: a field of the wrong type or a string not UTF-8 ({size} bytes)"


def _varint(buf: bytes, pos: int) -> tuple[int | None, int]:
    value = shift = 0
    while pos < len(buf):
        byte = buf[pos]
        pos += 1
        value |= (byte & 0x7F) << shift
        if byte < 0x80:
            return value, pos
        shift += 7
    return None, pos


def _is_batch(payload: bytes) -> bool:
    try:
        decode(payload)
    except WireError:
        return False
    return True


def _kind_of(code: int, expect_kind: Kind | None) -> Kind:
    kind = KINDS.get(code)
    if code == 0:
        raise WireError(f"not a {SCHEMA}: no stream kind (field 1)")
    if kind is None:
        raise WireError(f"unknown stream kind {code}")
    if expect_kind is not None and kind.code != expect_kind.code:
        raise WireError(f"stream kind {kind.name}, expected {expect_kind.name}")
    return kind


def _check_finite(data: np.ndarray, kind: Kind, seq: int) -> None:
    if not np.isfinite(data).all():
        r, c = np.argwhere(~np.isfinite(data))[0]
        raise WireError(f"{kind.name}: non-finite value in sample {r}, channel "
                        f"{kind.channels[c]} (seq {seq})")


def _decode_v1(payload: bytes, expect_kind: Kind | None) -> Batch:
    size = len(payload)
    if size < V1_HEADER_SIZE + V1_CRC_SIZE:
        raise WireError(f"truncated: {size} bytes, a version-1 batch has at least "
                        f"{V1_HEADER_SIZE + V1_CRC_SIZE}")
    if size > V1_MAX_PAYLOAD_BYTES:
        raise WireError(f"oversized: {size} bytes > {V1_MAX_PAYLOAD_BYTES}")
    magic, version, code, nch, n, seq, t0, dt, pub = V1_HEADER.unpack_from(payload, 0)
    if magic != MAGIC:
        raise WireError(f"bad magic {magic!r} (neither a {MAGIC!r} batch nor a {SCHEMA})")
    if version != V1_VERSION:
        raise WireError(f"schema version {version} of the {MAGIC!r} layout, this twin "
                        f"reads version {V1_VERSION} of it (and {SCHEMA})")
    kind = _kind_of(code, expect_kind)
    if nch != len(kind.channels):
        raise WireError(f"{kind.name}: {nch} channels, the schema has {len(kind.channels)}")
    expected = V1_HEADER_SIZE + 8 * n * nch + V1_CRC_SIZE
    if size != expected:
        raise WireError(f"{kind.name}: {size} bytes for {n} samples x {nch} channels "
                        f"(need {expected}: {'truncated' if size < expected else 'oversized'})")
    (crc,) = struct.unpack_from("<I", payload, size - V1_CRC_SIZE)
    if crc != zlib.crc32(payload[:size - V1_CRC_SIZE]):
        raise WireError(f"{kind.name}: CRC mismatch (corrupted payload)")
    if n == 0 or dt <= 0:
        raise WireError(f"{kind.name}: {n} samples with interval {dt} ns")
    data = np.frombuffer(payload, dtype="<f8", count=n * nch, offset=V1_HEADER_SIZE)
    data = data.reshape(n, nch).astype(np.float64)
    _check_finite(data, kind, seq)
    return Batch(kind, seq, t0, dt, data, pub)
