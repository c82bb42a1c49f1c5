"""Per-sample protobuf messages of the recordings (``multi_twin/v2/samples.proto``).

One message type per stream kind of the bus (:data:`twin.bus.wire.KINDS`): the kind's
name in CamelCase (``actuator_state`` -> ``ActuatorState``), field 1 the sample's
sensor-clock time ``sensor_time_ns`` (sfixed64), fields 2.. the kind's channels in
order, each named ``<channel>_<unit>`` (``ax_m_per_s2``, ``force_N``).

Every field has explicit presence and a fixed width, so protobuf writes a message of a
kind always as the same tags at the same offsets: ``0x09`` + 8 bytes of time, then for
field k its tag ``8k + 1`` (a varint: one byte up to field 15, two from 16) + 8 bytes of
a little-endian double. :func:`encode_samples` builds the messages of a whole batch
with one numpy assignment per run of same-width tags into that layout, and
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


def _varint(value: int) -> bytes:
    out = bytearray()
    while True:
        byte, value = value & 0x7F, value >> 7
        out.append(byte | (0x80 if value else 0))
        if not value:
            return bytes(out)


@functools.cache
def _layout(n_channels: int) -> tuple[np.ndarray, tuple[tuple[int, int, int, int], ...]]:
    """One message of ``n_channels`` values in the fixed layout: its bytes with every
    tag in place and zeros for the 64-bit words, and its runs of fields whose tags have
    the same width, each as (first byte, tag bytes, first word, words). A tag is one
    byte up to field 15 and two from field 16 (a car frame's 26 fields): one run or two."""
    row, runs = bytearray(), []
    for word, number in enumerate(range(1, n_channels + 2)):  # 1: the time, 2..: values
        tag = _varint((number << 3) | 1)  # wire type 1: 64 bits
        if runs and runs[-1][1] == len(tag):
            start, width, first, count = runs[-1]
            runs[-1] = (start, width, first, count + 1)
        else:
            runs.append((len(row), len(tag), word, 1))
        row += tag + bytes(8)
    return np.frombuffer(bytes(row), dtype=np.uint8), tuple(runs)


def _cells(rows: np.ndarray, run: tuple[int, int, int, int]) -> np.ndarray:
    """The (n, words, tag + 8) view of one run of fields in the messages ``rows``."""
    start, width, _, count = run
    return rows[:, start:start + count * (width + 8)].reshape(len(rows), count, width + 8)


def message_size(kind: wire.Kind) -> int:
    """Bytes of every message of a kind."""
    return len(_layout(len(kind.channels))[0])


def encode_samples(times_ns: np.ndarray, data: np.ndarray) -> np.ndarray:
    """The messages of ``len(times_ns)`` samples as one (n, message size) uint8 array.

    ``data`` has shape (n, channels); row i of the result is the serialized message
    of sample i, byte for byte what ``SerializeToString`` gives with every field set.
    The tags are broadcast from the layout's template, the time and values copied in as
    their 64-bit patterns (integers: no float rounding of any bit).
    """
    n, nch = data.shape
    template, runs = _layout(nch)
    words = np.empty((n, 1 + nch), dtype="<u8")
    words[:, 0] = np.asarray(times_ns, dtype="<i8").view("<u8")
    words[:, 1:] = np.ascontiguousarray(data, dtype="<f8").view("<u8")
    octets = words.view(np.uint8).reshape(n, 1 + nch, 8)
    rows = np.empty((n, len(template)), dtype=np.uint8)
    rows[:] = template
    for run in runs:
        _, width, first, count = run
        _cells(rows, run)[:, :, width:] = octets[:, first:first + count]
    return rows


def decode_samples(rows: np.ndarray, kind: wire.Kind) -> tuple[np.ndarray, np.ndarray] | None:
    """Times (n,) and values (n, channels) of messages given as an (n, size) uint8 array
    in the fixed layout; None if any message has other tags (written by another
    serializer: then :func:`parse_message` reads them one by one)."""
    nch = len(kind.channels)
    template, runs = _layout(nch)
    rows = np.ascontiguousarray(rows, dtype=np.uint8).reshape(-1, len(template))
    words = np.empty((len(rows), 1 + nch, 8), dtype=np.uint8)
    for run in runs:
        _, width, first, count = run
        cells = _cells(rows, run)
        if not (cells[:, :, :width] == _cells(template[None, :], run)[:, :, :width]).all():
            return None
        words[:, first:first + count] = cells[:, :, width:]
    words = words.reshape(len(rows), -1).view("<u8")
    return words[:, 0].view("<i8").astype(np.int64), \
        words[:, 1:].view("<f8").astype(np.float64)


def parse_message(data: bytes, kind: wire.Kind) -> tuple[int, np.ndarray]:
    """Time and values of one message of any valid serialization (absent field: 0)."""
    msg = message_class(kind).FromString(data)
    return int(msg.sensor_time_ns), np.array([getattr(msg, f) for f in field_names(kind)],
                                             dtype=np.float64)
