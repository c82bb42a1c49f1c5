"""Per-sample protobuf messages of the recordings (``multi_twin/v2/samples.proto``).

One message type per stream kind of the bus (:data:`twin.bus.wire.KINDS`): the kind's
name in CamelCase (``actuator_state`` -> ``ActuatorState``), field 1 the sample's
sensor-clock time ``sensor_time_ns`` (sfixed64), fields 2.. the kind's channels in
order, each named ``<channel>_<unit>`` (``ax_m_per_s2``, ``force_N``).

Every field has explicit presence and a fixed width, so protobuf writes a message of a
kind always as the same tags at the same offsets: ``0x09`` + 8 bytes of time, then for
field k ``8k + 1`` + 8 bytes of a little-endian double. :func:`encode_samples` builds the
messages of a whole batch with one numpy assignment into that layout, and
:func:`decode_samples` reads many back the same way; both are checked against protobuf's
own serializer and parser in the tests.
"""

from __future__ import annotations

import functools

import numpy as np

from twin.bus import wire

SCHEMA_ENCODING = "protobuf"
MESSAGE_ENCODING = "protobuf"
PACKAGE = "multi_twin.v2"
_UNIT_SUFFIX = {"m/s^2": "m_per_s2", "rad/s": "rad_per_s", "m/s": "m_per_s", "m": "m",
                "N": "N", "A": "A", "V": "V"}
_TAG_TIME = 0x09  # field 1, wire type 1 (64-bit)


def message_name(kind: wire.Kind) -> str:
    """The protobuf message of a kind, without the package (``Imu``, ``Travel``)."""
    return "".join(part.title() for part in kind.name.split("_"))


def full_name(kind: wire.Kind) -> str:
    """The fully qualified message name, the MCAP schema name (``multi_twin.v2.Imu``)."""
    return f"{PACKAGE}.{message_name(kind)}"


def field_names(kind: wire.Kind) -> list[str]:
    """The value fields of a kind's message, in channel order, units in the names."""
    return [f"{ch}_{_UNIT_SUFFIX[unit]}" for ch, unit in zip(kind.channels, kind.units,
                                                             strict=True)]


@functools.cache
def _module():
    from twin.schemas.multi_twin.v2 import samples_pb2
    return samples_pb2


def message_class(kind: wire.Kind):
    """The generated protobuf class of a kind."""
    return getattr(_module(), message_name(kind))


@functools.cache
def file_descriptor_set() -> bytes:
    """The serialized ``FileDescriptorSet`` of samples.proto: the MCAP schema data."""
    from google.protobuf import descriptor_pb2
    fds = descriptor_pb2.FileDescriptorSet()
    _module().DESCRIPTOR.CopyToProto(fds.file.add())
    return fds.SerializeToString()


@functools.cache
def sample_dtype(n_channels: int) -> np.dtype:
    """The packed numpy record of one message: (tag, value) pairs, little-endian."""
    fields = [("tag0", "u1"), ("sensor_time_ns", "<i8")]
    for j in range(n_channels):
        fields += [(f"tag{j + 1}", "u1"), (f"v{j}", "<f8")]
    return np.dtype(fields)


@functools.cache
def _tags(n_channels: int) -> tuple[int, ...]:
    return (_TAG_TIME, *(((j + 2) << 3) | 1 for j in range(n_channels)))


def message_size(kind: wire.Kind) -> int:
    """Bytes of every message of a kind."""
    return sample_dtype(len(kind.channels)).itemsize


def encode_samples(times_ns: np.ndarray, data: np.ndarray) -> np.ndarray:
    """The messages of ``len(times_ns)`` samples as one (n, message size) uint8 array.

    ``data`` has shape (n, channels); row i of the result is the serialized message
    of sample i, byte for byte what ``SerializeToString`` gives with every field set.
    The fields are 9-byte (tag, 8 bytes) cells: the tags are broadcast, the time and
    values copied in as their 64-bit patterns (integers: no float rounding of any bit).
    """
    n, nch = data.shape
    words = np.empty((n, 1 + nch), dtype="<u8")
    words[:, 0] = np.asarray(times_ns, dtype="<i8").view("<u8")
    words[:, 1:] = np.ascontiguousarray(data, dtype="<f8").view("<u8")
    cells = np.empty((n, 1 + nch, 9), dtype=np.uint8)
    cells[:, :, 0] = _tag_row(nch)
    cells[:, :, 1:] = words.view(np.uint8).reshape(n, 1 + nch, 8)
    return cells.reshape(n, -1)


@functools.cache
def _tag_row(n_channels: int) -> np.ndarray:
    return np.array(_tags(n_channels), dtype=np.uint8)


def decode_samples(rows: np.ndarray, kind: wire.Kind) -> tuple[np.ndarray, np.ndarray] | None:
    """Times (n,) and values (n, channels) of messages given as an (n, size) uint8 array
    in the fixed layout; None if any message has other tags (written by another
    serializer: then :func:`parse_message` reads them one by one)."""
    nch = len(kind.channels)
    rec = np.ascontiguousarray(rows).view(sample_dtype(nch)).reshape(-1)
    for j, tag in enumerate(_tags(nch)):
        if not (rec[f"tag{j}"] == tag).all():
            return None
    values = np.column_stack([rec[f"v{j}"] for j in range(nch)]) if nch else \
        np.empty((len(rec), 0))
    return rec["sensor_time_ns"].astype(np.int64), values.astype(np.float64)


def parse_message(data: bytes, kind: wire.Kind) -> tuple[int, np.ndarray]:
    """Time and values of one message of any valid serialization (absent field: 0)."""
    msg = message_class(kind).FromString(data)
    return int(msg.sensor_time_ns), np.array([getattr(msg, f) for f in field_names(kind)],
                                             dtype=np.float64)
