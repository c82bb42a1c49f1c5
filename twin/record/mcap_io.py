"""MCAP files of bus traffic: the writer, and a reader that also recovers torn files.

Layout (readable with the plain ``mcap`` package, no sidecar files):

- one **channel per key**; ``topic`` is the zenoh key, ``message_encoding`` the zenoh
  encoding string (e.g. ``application/octet-stream;multi.imu.v1``), and ``metadata``
  holds ``key``, ``schema``, ``version``, ``kind``, ``channels`` and ``units``
  (comma-separated, in sample order);
- one **schema record per stream kind**, named like the zenoh schema
  (``multi.imu.v1``), encoding :data:`SCHEMA_ENCODING`, whose data is a JSON document
  describing the binary batch layout (header fields with offset, size and type,
  sample rows, CRC) so a third party can decode a message from it alone;
- every **message** is one batch exactly as it travelled on the bus (the raw payload
  bytes); ``log_time`` is the sensor-clock time of the batch's first sample (ns),
  ``publish_time`` the publisher's clock from the batch header (ns), ``sequence`` the
  batch sequence number;
- a file-level metadata record ``multi-twin.recording`` says what the times mean and
  who wrote the file.

Messages are stored in arrival order, in **small uncompressed chunks**: a chunk is
closed when it exceeds :data:`CHUNK_SIZE_BYTES` or when its oldest message is older than
:data:`FLUSH_INTERVAL_S`, and the file is flushed to the OS after each chunk. A writer
killed mid-run therefore loses only the chunk it was filling (at most about
``FLUSH_INTERVAL_S`` of data) plus a torn record at the end of the file, and
:func:`read_recording` recovers every complete chunk with
:class:`mcap.stream_reader.StreamReader`. Chunks are not compressed: float64 sensor
noise hardly compresses, and a torn uncompressed chunk still shows how many messages it
held.
"""

from __future__ import annotations

import io
import json
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path

from twin.bus import wire
from twin.errors import InputError

SCHEMA_ENCODING = "multi-twin.batch-layout+json"
RECORDING_METADATA = "multi-twin.recording"
# 4 streams x 1 kHz in batches of 10 make about 200 kB/s; 32 KiB is ~0.15 s of that.
CHUNK_SIZE_BYTES = 32 * 1024
# A slower stream would fill a chunk slowly: close chunks on a timer too.
FLUSH_INTERVAL_S = 0.1

_MAGIC = b"\x89MCAP0\r\n"
_OP_CHUNK, _OP_MESSAGE, _OP_FOOTER = 0x06, 0x05, 0x02
_HEADER_FIELDS = ("magic", "version", "kind", "channels", "samples", "seq", "t0_ns",
                  "dt_ns", "publish_ns")
_STRUCT_TYPES = {"4s": ("bytes", 4), "B": ("uint8", 1), "H": ("uint16", 2),
                 "I": ("uint32", 4), "q": ("int64", 8)}


def encoding_string(kind: wire.Kind) -> str:
    """The zenoh encoding of a kind as a string (what ``str(zenoh.Encoding)`` gives)."""
    return f"application/octet-stream;{kind.schema}"


def layout_document(kind: wire.Kind) -> dict:
    """The JSON description of the binary batch layout of one kind (the schema data)."""
    fields, offset = [], 0
    for name, code in zip(_HEADER_FIELDS, ("4s", "B", "B", "H", "I", "I", "q", "q", "q"),
                          strict=True):
        typ, size = _STRUCT_TYPES[code]
        fields.append({"name": name, "offset": offset, "size": size, "type": typ})
        offset += size
    fields[0]["value"] = wire.MAGIC.decode()
    fields[1]["value"] = wire.VERSION
    fields[2]["value"] = kind.code
    fields[3]["value"] = len(kind.channels)
    return {
        "schema": kind.schema, "kind": kind.name, "kind_code": kind.code,
        "version": wire.VERSION, "byte_order": "little-endian",
        "header_size": wire.HEADER_SIZE, "header": fields,
        "samples": {"offset": wire.HEADER_SIZE, "type": "float64", "order": "row-major",
                    "shape": ["samples", "channels"], "channels": list(kind.channels),
                    "units": list(kind.units)},
        "crc": {"offset": "end-4", "size": 4, "type": "uint32",
                "algorithm": "CRC-32 (zlib) of all bytes before it"},
        "time": "sample k was taken at t0_ns + k * dt_ns on the sensor clock",
        "size": f"{wire.HEADER_SIZE} + 8 * samples * channels + 4 bytes",
    }


def channel_metadata(key: str, kind: wire.Kind) -> dict[str, str]:
    return {"key": key, "schema": kind.schema, "version": str(wire.VERSION),
            "kind": kind.name, "channels": ",".join(kind.channels),
            "units": ",".join(kind.units)}


class RecordingWriter:
    """Writes batches to an MCAP file in small chunks, one channel per key.

    Parameters
    ----------
    path : output file (overwritten).
    info : extra strings for the ``multi-twin.recording`` metadata record.
    chunk_size_bytes, flush_interval_s : when a chunk is closed and flushed to the OS.
    """

    def __init__(self, path: str | Path, info: dict[str, str] | None = None,
                 chunk_size_bytes: int = CHUNK_SIZE_BYTES,
                 flush_interval_s: float = FLUSH_INTERVAL_S):
        from mcap.writer import CompressionType, Writer
        self.path = Path(path)
        try:
            self._file = open(self.path, "wb")  # noqa: SIM115 (kept open until close())
        except OSError as exc:
            raise InputError(f"{path}: cannot write ({exc.strerror})") from None
        self._writer = Writer(self._file, chunk_size=chunk_size_bytes,
                              compression=CompressionType.NONE)
        self._writer.start(profile="", library="multi-twin")
        meta = {"log_time": "sensor-clock time of the batch's first sample, ns",
                "publish_time": "publisher clock from the batch header, ns",
                "sequence": "batch sequence number from the header",
                "message_data": "one wire batch, bytes as received (see the schema)",
                "created_utc_ns": str(time.time_ns()), **(info or {})}
        self._writer.add_metadata(RECORDING_METADATA, meta)
        self._file.flush()
        self.flush_interval_s = flush_interval_s
        self._schemas: dict[int, int] = {}
        self._channels: dict[str, tuple[int, wire.Kind]] = {}
        self._pending_since: float | None = None
        self.counts: dict[str, int] = {}
        self.chunks = 0
        self.closed = False

    def kind_of(self, key: str) -> wire.Kind | None:
        """The kind of the channel of ``key``, once it has one."""
        entry = self._channels.get(key)
        return entry[1] if entry else None

    def add(self, key: str, payload: bytes, batch: wire.Batch, encoding: str | None = None,
            now_s: float | None = None) -> None:
        """Append one decoded batch; ``payload`` is stored unchanged."""
        if key not in self._channels:
            kind = batch.kind
            if kind.code not in self._schemas:
                self._schemas[kind.code] = self._writer.register_schema(
                    kind.schema, SCHEMA_ENCODING,
                    json.dumps(layout_document(kind), indent=1).encode())
            cid = self._writer.register_channel(
                key, encoding or encoding_string(kind), self._schemas[kind.code],
                channel_metadata(key, kind))
            self._channels[key] = (cid, kind)
        cid = self._channels[key][0]
        self._writer.add_message(cid, log_time=batch.t0_ns & 0xFFFFFFFFFFFFFFFF,
                                 data=bytes(payload),
                                 publish_time=batch.publish_ns & 0xFFFFFFFFFFFFFFFF,
                                 sequence=batch.seq)
        self.counts[key] = self.counts.get(key, 0) + 1
        now_s = time.monotonic() if now_s is None else now_s
        if self._pending_since is None:
            self._pending_since = now_s
        # The mcap writer closes chunks by size; the file buffer must reach the OS too.
        self._file.flush()
        self.tick(now_s)

    def tick(self, now_s: float | None = None) -> None:
        """Close the chunk in progress if its oldest message waited long enough."""
        now_s = time.monotonic() if now_s is None else now_s
        if self._pending_since is not None and \
                now_s - self._pending_since >= self.flush_interval_s:
            self.flush()

    def flush(self) -> None:
        """Close the chunk in progress and hand everything to the OS (no fsync)."""
        if self._pending_since is not None:
            self._writer.flush()
            self._pending_since = None

    def close(self) -> None:
        """Finish the file (summary, indexes, footer) and close it."""
        if self.closed:
            return
        self._writer.finish()
        self._file.close()
        self.closed = True


@dataclass
class Channel:
    """A channel of a recording: its key, encoding, kind and metadata."""

    id: int
    key: str
    message_encoding: str
    metadata: dict[str, str]
    schema_name: str

    @property
    def kind(self) -> wire.Kind | None:
        return wire.KIND_BY_NAME.get(self.metadata.get("kind", ""))


@dataclass
class Message:
    """One recorded message: raw payload bytes and the MCAP times (ns)."""

    key: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int
    sequence: int


@dataclass
class Recording:
    """The readable content of an MCAP recording, in file (arrival) order.

    ``recovered`` is True for a file whose writer never finished it; then ``lost_bytes``
    counts the torn tail after the last complete record and ``torn_messages`` the
    complete messages seen inside a torn last chunk (not returned: a torn chunk's CRC
    cannot be checked). Messages still in the writer's memory leave no trace.
    """

    path: str
    channels: dict[int, Channel]
    messages: list[Message]
    size_bytes: int
    chunks: int
    recovered: bool = False
    lost_bytes: int = 0
    torn_messages: int = 0
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)

    def counts(self) -> dict[str, int]:
        out: dict[str, int] = {c.key: 0 for c in self.channels.values()}
        for m in self.messages:
            out[m.key] += 1
        return out

    def channel(self, key: str) -> Channel:
        for c in self.channels.values():
            if c.key == key:
                return c
        raise InputError(f"{self.path}: no channel {key!r}")


def read_recording(path: str | Path) -> Recording:
    """Read a finished MCAP recording or recover an unfinished one.

    Raises :class:`InputError` for a missing file, a file that is not MCAP, and a file
    with no complete chunk to recover.
    """
    from mcap.exceptions import McapError
    from mcap.records import Channel as McapChannel
    from mcap.records import Chunk, DataEnd, Footer, Metadata, Schema
    from mcap.records import Message as McapMessage
    from mcap.stream_reader import StreamReader, breakup_chunk

    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    if not raw.startswith(_MAGIC):
        raise InputError(f"{path}: not an MCAP file (no MCAP magic at the start)")
    complete, finished = _complete_prefix(raw)
    schemas: dict[int, str] = {}
    channels: dict[int, Channel] = {}
    messages: list[Message] = []
    metadata: dict[str, dict[str, str]] = {}
    chunks = 0
    ended = False
    prefix = raw[:complete + 8] if finished else raw[:complete]  # + the closing magic
    reader = StreamReader(io.BytesIO(prefix), emit_chunks=True, validate_crcs=True)
    records = reader.records
    good_end = 8
    try:
        for rec in records:
            if isinstance(rec, Chunk):
                # Break up the chunk here so that a bad one stops the recovery
                # cleanly instead of half-yielding it.
                inner = breakup_chunk(rec, validate_crc=True)
                chunks += 1
            else:
                inner = [rec]
            for r in inner:
                if isinstance(r, Schema):
                    schemas[r.id] = r.name
                elif isinstance(r, McapChannel):
                    channels[r.id] = Channel(r.id, r.topic, r.message_encoding,
                                             dict(r.metadata), schemas.get(r.schema_id, ""))
                elif isinstance(r, McapMessage):
                    ch = channels.get(r.channel_id)
                    if ch is None:
                        raise InputError(f"{path}: message on unknown channel "
                                         f"{r.channel_id}")
                    messages.append(Message(ch.key, bytes(r.data), r.log_time,
                                            r.publish_time, r.sequence))
                elif isinstance(r, Metadata):
                    metadata[r.name] = dict(r.metadata)
                elif isinstance(r, (DataEnd, Footer)):
                    ended = True
            if not ended:
                good_end = reader._stream.count  # bytes read so far, magic included
    except (McapError, ValueError, struct.error, UnicodeDecodeError) as exc:
        if finished:
            raise InputError(f"{path}: corrupt MCAP file ({type(exc).__name__}: "
                             f"{exc})") from None
        # A corrupt record in an unfinished file: keep what came before it.
    recovered = not (finished and ended)
    lost = len(raw) - good_end if recovered else 0
    if recovered and not messages:
        raise InputError(f"{path}: truncated MCAP file with no complete chunk to recover "
                         f"({len(raw)} bytes)")
    return Recording(str(path), channels, messages, len(raw), chunks, recovered,
                     lost, _torn_messages(raw, good_end) if recovered else 0, metadata)


def _complete_prefix(raw: bytes) -> tuple[int, bool]:
    """Length of the run of complete records after the magic, and whether a footer and
    the closing magic end the file."""
    pos, size = 8, len(raw)
    while pos + 9 <= size:
        op, length = struct.unpack_from("<BQ", raw, pos)
        end = pos + 9 + length
        if end > size:
            break
        pos = end
        if op == _OP_FOOTER:
            return pos, raw[pos:pos + 8] == _MAGIC
    return pos, False


def _torn_messages(raw: bytes, pos: int) -> int:
    """Complete message records inside a torn (uncompressed) chunk starting at ``pos``."""
    try:
        op, _ = struct.unpack_from("<BQ", raw, pos)
        if op != _OP_CHUNK:
            return 0
        p = pos + 9 + 8 + 8 + 8 + 4
        (clen,) = struct.unpack_from("<I", raw, p)
        if raw[p + 4:p + 4 + clen] != b"":
            return 0  # compressed: its records cannot be walked
        p += 4 + clen + 8
        n = 0
        while p + 9 <= len(raw):
            op, length = struct.unpack_from("<BQ", raw, p)
            if p + 9 + length > len(raw):
                break
            n += op == _OP_MESSAGE
            p += 9 + length
        return n
    except struct.error:
        return 0
