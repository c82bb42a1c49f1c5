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

import functools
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
def _tag(number: int, wire_type: int) -> int:
    return number << 3 | wire_type


# The layout batch.proto fixes for fields 1..7 and the samples' tag: tag, value, ... in
# field order (a one-byte kind, fixed32, sfixed64). What encode writes, and what decode
# reads with one unpack when every tag is in its place; anything else goes to protobuf.
_FIXED = struct.Struct("<BBBIBIBIBqBqBqB")
_FIXED_TAGS = (_tag(1, 0), _tag(2, 5), _tag(3, 5), _tag(4, 5), _tag(5, 1), _tag(6, 1),
               _tag(7, 1), _tag(8, 2))
_STREAM_TAG = _tag(10, 2)
# the CRC trailer, the batch's last bytes: field 11's tag and its fixed32 value
_CRC_TRAILER = struct.Struct("<BI")
_CRC_TAG = _tag(11, 5)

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


_ONE_STREAM_KINDS = (
    Kind(batch_pb2.STREAM_KIND_IMU, "imu", ("ax", "ay", "az", "gx", "gy", "gz"),
         ("m/s^2", "m/s^2", "m/s^2", "rad/s", "rad/s", "rad/s")),
    Kind(batch_pb2.STREAM_KIND_ACTUATOR_STATE, "actuator_state",
         ("force", "i_q", "i_d", "u_q", "u_d"), ("N", "A", "A", "V", "V")),
    Kind(batch_pb2.STREAM_KIND_ACTUATOR_COMMAND, "actuator_command", ("force",), ("N",)),
    Kind(batch_pb2.STREAM_KIND_TRAVEL, "travel", ("s", "v", "a"), ("m", "m/s", "m/s^2")),
    Kind(batch_pb2.STREAM_KIND_RESIDUAL, "residual", ("ax", "ay", "az", "gx", "gy", "gz"),
         ("m/s^2", "m/s^2", "m/s^2", "rad/s", "rad/s", "rad/s")),
)
# a car's sensor streams and their kinds, in the order a car frame holds them side by side
SENSOR_STREAM_KINDS = {"cabin": "imu", "sledge": "imu", "actuator1": "actuator_state",
                       "actuator2": "actuator_state", "travel": "travel"}


def _side_by_side(code: int, name: str, parts: dict[str, str],
                  by_name: dict[str, Kind]) -> Kind:
    """A kind whose batch holds the kinds of ``parts`` ({part: kind name}) side by side,
    its channels named ``<part>_<channel>``, in the order of ``parts``."""
    kinds = [(part, by_name[kind]) for part, kind in parts.items()]
    return Kind(code, name, tuple(f"{part}_{ch}" for part, k in kinds for ch in k.channels),
                tuple(u for _, k in kinds for u in k.units))


_BY_NAME = {k.name: k for k in _ONE_STREAM_KINDS}
# every sensor stream of a car in one batch (STREAM_KIND_CAR_FRAME in batch.proto)
CAR_FRAME = _side_by_side(batch_pb2.STREAM_KIND_CAR_FRAME, "car_frame", SENSOR_STREAM_KINDS,
                          _BY_NAME)
CAR_FRAME_STREAM = "frame"  # a car frame's stream name (over UDP, and the twin's)
# the twin's prediction of the cabin IMU and the residual of one block in one batch
# (STREAM_KIND_TWIN_OUTPUT): what a twin publishes per car and block
TWIN_OUTPUT = _side_by_side(batch_pb2.STREAM_KIND_TWIN_OUTPUT, "twin_output",
                            {"predicted": "imu", "residual": "residual"}, _BY_NAME)
# the columns of a twin output batch that hold the prediction, and the residual
OUTPUT_PREDICTED = slice(0, len(_BY_NAME["imu"].channels))
OUTPUT_RESIDUAL = slice(OUTPUT_PREDICTED.stop, len(TWIN_OUTPUT.channels))
KINDS = {k.code: k for k in (*_ONE_STREAM_KINDS, CAR_FRAME, TWIN_OUTPUT)}
KIND_BY_NAME = {k.name: k for k in KINDS.values()}
# the kind of each stream a car's gateway may send, by stream name: the five sensor
# streams, and the car frame that holds them side by side
STREAM_KIND = {**{stream: KIND_BY_NAME[kind] for stream, kind in SENSOR_STREAM_KINDS.items()},
               CAR_FRAME_STREAM: CAR_FRAME}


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


def max_samples(kind: Kind) -> int:
    """The most samples a batch of ``kind`` may hold: :data:`MAX_SAMPLES`, or fewer where
    its channels would pass :data:`MAX_PAYLOAD_BYTES` (a car frame: 3200)."""
    room = MAX_PAYLOAD_BYTES - 128 - MAX_STREAM_CHARS
    return min(MAX_SAMPLES, room // (8 * len(kind.channels)))


def encode(batch: Batch) -> bytes:
    """The serialized ``SampleBatch`` of ``batch``, its CRC trailer last; :class:`WireError`
    if it is not one."""
    data = np.ascontiguousarray(batch.data, dtype="<f8")
    kind = batch.kind
    if data.ndim != 2 or data.shape[1] != len(kind.channels):
        raise WireError(f"{kind.name}: data shape {data.shape}, need (n, {len(kind.channels)})")
    n, nch = data.shape
    if not 0 < n <= MAX_SAMPLES:
        raise WireError(f"{kind.name}: {n} samples (1..{MAX_SAMPLES})")
    if n > max_samples(kind):
        raise WireError(f"{kind.name}: {n} samples x {nch} channels exceed the "
                        f"{MAX_PAYLOAD_BYTES} bytes a batch may have: send fewer samples")
    if batch.dt_ns <= 0:
        raise WireError(f"{kind.name}: sample interval {batch.dt_ns} ns must be > 0")
    if len(batch.stream) > MAX_STREAM_CHARS:
        raise WireError(f"{kind.name}: stream name of {len(batch.stream)} characters "
                        f"(at most {MAX_STREAM_CHARS})")
    samples = data.tobytes()
    t1, t2, t3, t4, t5, t6, t7, t8 = _FIXED_TAGS
    try:
        head = _FIXED.pack(t1, kind.code, t2, nch, t3, n, t4, batch.seq & 0xFFFFFFFF,
                           t5, batch.t0_ns, t6, batch.dt_ns, t7, batch.publish_ns, t8)
    except struct.error:
        raise WireError(f"{kind.name}: a time past int64 ns (t0 {batch.t0_ns}, dt "
                        f"{batch.dt_ns}, publish {batch.publish_ns})") from None
    parts = [head, _varint_bytes(len(samples)), samples]
    if batch.stream:
        stream = batch.stream.encode()
        parts += [bytes((_STREAM_TAG,)), _varint_bytes(len(stream)), stream]
    body = b"".join(parts)
    return body + _CRC_TRAILER.pack(_CRC_TAG, zlib.crc32(body))


def decode(payload: bytes | memoryview, expect_kind: Kind | None = None) -> Batch:
    """Parse and check one batch (version 2, or the version-1 layout); raise
    :class:`WireError` saying what is wrong."""
    payload = bytes(payload)
    if payload[:1] == MAGIC[:1]:
        return _decode_v1(payload, expect_kind)
    code, nch, n, seq, t0, dt, pub, buf, offset, size, stream, crc_ok = (
        _read_fixed(payload) or _read_general(payload))
    kind = _kind_of(code, expect_kind)
    if nch != len(kind.channels):
        raise WireError(f"{kind.name}: {nch} channels, the schema has {len(kind.channels)}")
    if not 0 < n <= MAX_SAMPLES:
        raise WireError(f"{kind.name}: {n} samples (1..{MAX_SAMPLES}), seq {seq}")
    if size != 8 * n * nch:
        raise WireError(f"{kind.name}: {size} bytes of samples for {n} samples x "
                        f"{nch} channels (need {8 * n * nch}: "
                        f"{'truncated' if size < 8 * n * nch else 'oversized'})")
    if crc_ok is None:
        raise WireError(f"{kind.name}: no CRC (field crc32), seq {seq}")
    if not crc_ok:
        raise WireError(f"{kind.name}: CRC mismatch (corrupted payload), seq {seq}")
    if dt <= 0:
        raise WireError(f"{kind.name}: sample interval {dt} ns must be > 0, seq {seq}")
    data = np.frombuffer(buf, dtype="<f8", count=n * nch, offset=offset)
    data = data.reshape(n, nch).astype(np.float64)
    _check_finite(data, kind, seq)
    return Batch(kind, seq, t0, dt, data, pub, stream)


def peek(payload: bytes | memoryview) -> Header | None:
    """The fields of a batch but its samples (version 2 or 1), unchecked; None when the
    payload is no batch at all (a JSON health message, an abort). :func:`decode` checks."""
    payload = bytes(payload)
    if payload[:1] == MAGIC[:1]:
        if len(payload) < V1_HEADER_SIZE or payload[:4] != MAGIC:
            return None
        _, _, code, _, n, seq, t0, dt, pub = V1_HEADER.unpack_from(payload, 0)
        return Header(code, n, seq, t0, dt, pub)
    if len(payload) >= _FIXED.size:
        head = _FIXED.unpack_from(payload)
        if head[::2] == _FIXED_TAGS:
            kind, _, n, seq, t0, dt, pub = head[1::2]
            return Header(kind, n, seq, t0, dt, pub) if kind in KINDS else None
    msg = _Message()
    try:
        msg.ParseFromString(payload)
    except DecodeError:
        return None
    if msg.kind not in KINDS or not msg.HasField("crc32"):
        return None
    return Header(msg.kind, msg.sample_count, msg.sequence_number, msg.first_sample_time_ns,
                  msg.sample_interval_ns, msg.publish_time_ns)


def batch_encoding():
    """The zenoh encoding of every batch: protobuf, naming the message (one for every
    kind: the batch says its kind)."""
    import zenoh
    return zenoh.Encoding.APPLICATION_PROTOBUF.with_schema(SCHEMA)


# what _read_fixed and _read_general return: kind, channel_count, sample_count, seq, t0,
# dt, publish time, the samples as (buffer, offset, size in bytes), the stream, and
# whether the CRC holds (None: no CRC)
_Fields = tuple[int, int, int, int, int, int, int, bytes, int, int, str, "bool | None"]


def _crc_ok(payload: bytes) -> bool | None:
    """Whether the CRC trailer holds; None when the payload does not end with one."""
    size = len(payload) - _CRC_TRAILER.size
    if size < 0 or payload[size] != _CRC_TAG:
        return None
    return _crc_holds(payload, size)


def _crc_holds(payload: bytes, size: int) -> bool:
    """Whether the trailer at ``size`` holds the CRC-32 of the ``size`` bytes before it."""
    return _CRC_TRAILER.unpack_from(payload, size)[1] == zlib.crc32(payload[:size])


def _read_fixed(payload: bytes) -> _Fields | None:
    """The fields of a batch in the layout :func:`encode` writes (batch.proto), or None
    when it is not in that layout (then :func:`_read_general` decides)."""
    size = len(payload) - _CRC_TRAILER.size  # the body's
    if size < _FIXED.size + 1 or size > MAX_PAYLOAD_BYTES or payload[size] != _CRC_TAG:
        return None
    head = _FIXED.unpack_from(payload)
    if head[::2] != _FIXED_TAGS:
        return None
    pos = _FIXED.size  # the samples' length, a varint of at most 3 bytes (< 2**21)
    length = payload[pos]
    if length < 0x80:
        pos += 1
    elif payload[pos + 1] < 0x80:
        length = (length & 0x7F) | payload[pos + 1] << 7
        pos += 2
    elif payload[pos + 2] < 0x80:
        length = (length & 0x7F) | (payload[pos + 1] & 0x7F) << 7 | payload[pos + 2] << 14
        pos += 3
    else:
        return None
    end = pos + length
    stream = ""
    if end < size:  # the stream name, under 128 bytes: a one-byte length
        chars = payload[end + 1]
        if payload[end] != _STREAM_TAG or chars >= 0x80:
            return None
        try:
            stream = payload[end + 2:end + 2 + chars].decode()
        except UnicodeDecodeError:
            return None
        end += 2 + chars
    if end != size:
        return None
    return (*head[1::2], payload, pos, length, stream, _crc_holds(payload, size))


def _read_general(payload: bytes) -> _Fields:
    """The fields of any serialized batch, parsed by protobuf; :class:`WireError` when
    it is none."""
    if not payload:
        raise WireError("truncated: an empty payload")
    if len(payload) > MAX_PAYLOAD_BYTES:
        raise WireError(f"oversized: {len(payload)} bytes > {MAX_PAYLOAD_BYTES}")
    msg = _Message()
    try:
        msg.ParseFromString(payload)
    except DecodeError:
        raise WireError(_why_unparsable(payload)) from None
    crc_ok = _crc_ok(payload) if msg.HasField("crc32") else None
    if crc_ok is None and msg.HasField("crc32"):
        raise WireError(f"the CRC (field crc32) is not the last {_CRC_TRAILER.size} bytes "
                        f"of the batch, where {SCHEMA} puts it")
    samples = msg.samples_f64le
    return (msg.kind, msg.channel_count, msg.sample_count, msg.sequence_number,
            msg.first_sample_time_ns, msg.sample_interval_ns, msg.publish_time_ns,
            samples, 0, len(samples), msg.stream, crc_ok)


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


@functools.lru_cache(maxsize=256)  # a stream's batches repeat one sample length
def _varint_bytes(value: int) -> bytes:
    out = bytearray()
    while value >= 0x80:
        out.append(value & 0x7F | 0x80)
        value >>= 7
    out.append(value)
    return bytes(out)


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
    # count_nonzero is half the time of .all() on a batch of tens of samples
    if np.count_nonzero(np.isfinite(data)) != data.size:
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
