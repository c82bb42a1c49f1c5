"""Reading recordings of format v1 and v2, and recovering torn ones.

:func:`read_recording` gives the bus traffic back as it travelled: one
:class:`Message` per bus message in file (arrival) order, a batch of samples
(:attr:`Message.batch`, a :class:`twin.bus.wire.Batch`) or a health object
(:attr:`Message.doc`). A v2 file's per-sample messages are grouped back into their
batches: consecutive samples of a channel with the same ``sequence`` and
``publish_time`` and rising sensor time; the interval of a one-sample batch is the
channel's ``sample_interval_ns``. A v1 file's messages are the batches' bytes
(:mod:`twin.record.mcap_v1`).

Chunks are decompressed and walked here, and the fixed-layout sample messages of a
channel decoded together with numpy (:func:`twin.record.samples.decode_samples`): a
fifteen-minute recording holds millions of them.
"""

from __future__ import annotations

import io
import json
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from twin.bus import wire
from twin.errors import InputError
from twin.record import health, mcap_v1, samples

_MAGIC = b"\x89MCAP0\r\n"
_OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_FOOTER = 0x03, 0x04, 0x05, 0x02
_HEAD = np.dtype([("op", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                  ("log_time", "<u8"), ("publish_time", "<u8")])  # a message record's head


@dataclass
class Channel:
    """A channel of a recording: its key, encodings, schema and metadata."""

    id: int
    key: str
    message_encoding: str
    metadata: dict[str, str]
    schema_name: str
    schema_encoding: str = ""

    @property
    def kind(self) -> wire.Kind | None:
        return wire.KIND_BY_NAME.get(self.metadata.get("kind", ""))

    @property
    def format(self) -> str:
        """``1`` (whole wire batches) or ``2`` (one message per sample, or JSON)."""
        return "1" if mcap_v1.is_v1_channel(self.message_encoding, self.schema_encoding) \
            else self.metadata.get("format", "2")


class Message:
    """One bus message of a recording: a batch of samples or a health object.

    ``log_time_ns`` and ``publish_time_ns`` are the MCAP times of its first sample (v2:
    Unix clock; v1: the sensor and the publisher clock), ``sequence`` the batch's.
    """

    __slots__ = ("key", "log_time_ns", "publish_time_ns", "sequence", "doc", "_raw",
                 "_batch")

    def __init__(self, key: str, log_time_ns: int, publish_time_ns: int, sequence: int,
                 batch: wire.Batch | None = None, raw: bytes | None = None,
                 doc: dict | None = None):
        self.key, self.log_time_ns, self.publish_time_ns = key, log_time_ns, publish_time_ns
        self.sequence, self._batch, self._raw, self.doc = sequence, batch, raw, doc

    @property
    def batch(self) -> wire.Batch | None:
        """The samples (None: a health object). WireError: a v1 payload that does not
        decode."""
        if self._batch is None and self._raw is not None and self.doc is None:
            self._batch = wire.decode(self._raw)
        return self._batch

    @property
    def data(self) -> bytes:
        """The message as a bus payload: v1 the bytes as recorded, v2 the batch encoded
        by :func:`twin.bus.wire.encode`; a health object as JSON."""
        if self._raw is not None:
            return self._raw
        if self.doc is not None:
            return json.dumps(self.doc).encode()
        return wire.encode(self._batch)

    def __repr__(self) -> str:
        return (f"Message({self.key!r}, log_time_ns={self.log_time_ns}, "
                f"sequence={self.sequence})")


@dataclass
class Recording:
    """The readable content of an MCAP recording, in file (arrival) order.

    ``recovered`` is True for a file whose writer never finished it; then ``lost_bytes``
    counts the torn tail after the last complete record and ``torn_messages`` the
    complete messages seen inside a torn last chunk (not returned: a torn chunk's CRC
    cannot be checked). Messages still in the writer's memory leave no trace.
    ``attachments`` maps a name to (media type, bytes); ``mcap_messages`` counts the
    MCAP message records (v2: one per sample).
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
    attachments: dict[str, tuple[str, bytes]] = field(default_factory=dict)
    mcap_messages: int = 0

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

    @property
    def format(self) -> str:
        """``1`` or ``2`` (the newest of its channels'; ``2`` with no channel)."""
        return max((c.format for c in self.channels.values()), default="2")


def read_recording(path: str | Path) -> Recording:
    """Read a finished MCAP recording (format v1 or v2) or recover an unfinished one.

    Raises :class:`InputError` for a missing file, a file that is not MCAP, and a file
    with no complete chunk to recover.
    """
    from mcap.exceptions import McapError

    path = Path(path)
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    if not raw.startswith(_MAGIC):
        raise InputError(f"{path}: not an MCAP file (no MCAP magic at the start)")
    complete, finished = _complete_prefix(raw)
    top = _TopLevel()
    try:
        top.walk(raw, complete)
    except (McapError, ValueError, struct.error, UnicodeDecodeError, InputError) as exc:
        if finished:
            raise InputError(f"{path}: corrupt MCAP file ({type(exc).__name__}: "
                             f"{exc})") from None
        # A corrupt record in an unfinished file: keep what came before it.
    except Exception as exc:  # zstandard.ZstdError and kin: a torn or corrupt chunk
        if finished or "zstd" not in type(exc).__module__.lower():
            raise InputError(f"{path}: corrupt MCAP file ({type(exc).__name__}: "
                             f"{exc})") from None
    asm = top.asm
    messages = asm.messages()
    recovered = not (finished and top.ended)
    lost = len(raw) - top.good_end if recovered else 0
    if recovered and not messages:
        raise InputError(f"{path}: truncated MCAP file with no complete chunk to recover "
                         f"({len(raw)} bytes)")
    return Recording(str(path), asm.channels, messages, len(raw), top.chunks, recovered,
                     lost, mcap_v1.torn_messages(raw, top.good_end) if recovered else 0,
                     top.metadata, top.attachments, asm.n_records)


class _TopLevel:
    """The records of the data section, walked here: the message indexes after every
    chunk (one entry per sample) are skipped, not parsed, and so is the summary."""

    def __init__(self):
        self.asm = _Assembler()
        self.metadata: dict[str, dict[str, str]] = {}
        self.attachments: dict[str, tuple[str, bytes]] = {}
        self.chunks = 0
        self.ended = False
        self.good_end = 8  # after the last record read whole, magic included

    def walk(self, raw: bytes, complete: int) -> None:
        from mcap.data_stream import ReadDataStream
        from mcap.opcode import Opcode
        from mcap.records import Attachment, Channel, Chunk, Message, Metadata, Schema
        readers = {Opcode.SCHEMA: Schema.read, Opcode.CHANNEL: Channel.read,
                   Opcode.CHUNK: Chunk.read, Opcode.METADATA: Metadata.read,
                   Opcode.ATTACHMENT: Attachment.read}
        view = memoryview(raw)
        pos = 8
        while pos + 9 <= complete:
            op, length = struct.unpack_from("<BQ", raw, pos)
            end = pos + 9 + length
            if op in (Opcode.DATA_END, Opcode.FOOTER):
                self.ended = True
                return
            if op in readers or op == Opcode.MESSAGE:
                stream = ReadDataStream(io.BytesIO(view[pos + 9:end]))
                rec = Message.read(stream, length) if op == Opcode.MESSAGE else \
                    readers[op](stream)
                if op == Opcode.CHUNK:
                    # walked whole before it counts, so a bad chunk stops the recovery
                    # cleanly instead of half-yielding it
                    self.asm.chunk(_chunk_data(rec))
                    self.chunks += 1
                elif op == Opcode.METADATA:
                    self.metadata[rec.name] = dict(rec.metadata)
                elif op == Opcode.ATTACHMENT:
                    self.attachments[rec.name] = (rec.media_type, bytes(rec.data))
                else:
                    self.asm.record(rec)
            pos = self.good_end = end


def _chunk_data(chunk) -> bytes:
    if chunk.compression == "zstd":
        import zstandard
        data = zstandard.ZstdDecompressor().decompress(
            chunk.data, max_output_size=chunk.uncompressed_size)
    elif chunk.compression == "":
        data = bytes(chunk.data)
    else:
        raise ValueError(f"chunk compression {chunk.compression!r} (zstd or none)")
    if len(data) != chunk.uncompressed_size:
        raise ValueError(f"chunk of {len(data)} bytes, its header says "
                         f"{chunk.uncompressed_size}")
    if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
        raise ValueError("chunk CRC mismatch")
    return data


class _Assembler:
    """Collects the records of a file and builds its messages (see the module docstring).

    Positions: the offset of a record in the concatenation of every chunk's records,
    which orders the messages as they were written."""

    def __init__(self):
        self.schemas: dict[int, tuple[str, str]] = {}  # id: name, encoding
        self.channels: dict[int, Channel] = {}
        self.parts: dict[int, list[dict]] = {}  # v2 sample channel: decoded runs
        self.singles: list[tuple[int, Message]] = []  # (position, message)
        self.base = 0
        self.n_records = 0

    def record(self, rec) -> None:
        from mcap.records import Channel as McapChannel
        from mcap.records import Message as McapMessage
        from mcap.records import Schema
        if isinstance(rec, Schema):
            self.schemas[rec.id] = (rec.name, rec.encoding)
        elif isinstance(rec, McapChannel):
            name, enc = self.schemas.get(rec.schema_id, ("", ""))
            self.channels[rec.id] = Channel(rec.id, rec.topic, rec.message_encoding,
                                            dict(rec.metadata), name, enc)
        elif isinstance(rec, McapMessage):  # outside chunks (another writer)
            self._single(self.base, rec.channel_id, rec.sequence, rec.log_time,
                         rec.publish_time, bytes(rec.data))
            self.base += 1

    def chunk(self, buf: bytes) -> None:
        from mcap.data_stream import ReadDataStream
        from mcap.records import Channel as McapChannel
        from mcap.records import Schema
        offsets: dict[int, list[int]] = {}
        pos, size, unpack = 0, len(buf), struct.unpack_from
        while pos < size:
            op, length = unpack("<BQ", buf, pos)
            end = pos + 9 + length
            if end > size:
                raise ValueError(f"a record runs past the end of its chunk ({end} > {size})")
            if op == _OP_MESSAGE:
                found = offsets.setdefault(unpack("<H", buf, pos + 9)[0], [])
                found.append(pos)
                # the rest of its batch: records of the same channel and length (the
                # opcode, length and channel bytes are the same), back to back
                prefix, step = buf[pos:pos + 11], end - pos
                while buf[end:end + 11] == prefix and end + step <= size:
                    found.append(end)
                    end += step
            elif op in (_OP_SCHEMA, _OP_CHANNEL):
                stream = ReadDataStream(io.BytesIO(buf[pos + 9:end]))
                self.record(Schema.read(stream) if op == _OP_SCHEMA
                            else McapChannel.read(stream))
            pos = end
        arr = np.frombuffer(buf, dtype=np.uint8)
        done: list = []
        for cid, offs in offsets.items():
            ch = self.channels.get(cid)
            if ch is None:
                raise InputError(f"message on unknown channel {cid}")
            done.append((cid, self._decode(ch, arr, buf, np.array(offs, dtype=np.int64))))
        for cid, result in done:  # the chunk is whole: keep it
            if isinstance(result, dict):
                self.parts.setdefault(cid, []).append(result)
            else:
                self.singles += result
        self.n_records += sum(len(o) for o in offsets.values())
        self.base += size

    def _decode(self, ch: Channel, arr: np.ndarray, buf: bytes, offs: np.ndarray):
        kind = ch.kind
        if ch.format != "1" and kind is not None and \
                ch.message_encoding == samples.MESSAGE_ENCODING:
            reclen = _HEAD.itemsize + samples.message_size(kind)
            if offs[-1] + reclen <= len(arr):
                rows = arr[offs[:, None] + np.arange(reclen)]
                head = rows[:, :_HEAD.itemsize].copy().view(_HEAD).reshape(-1)
                if (head["length"] == reclen - 9).all():
                    got = samples.decode_samples(rows[:, _HEAD.itemsize:], kind)
                    if got is not None:
                        return {"pos": self.base + offs, "seq": head["sequence"],
                                "log": head["log_time"].astype(np.int64),
                                "pub": head["publish_time"].astype(np.int64),
                                "t": got[0], "values": got[1]}
            return self._parsed(ch, buf, offs)
        out = []
        for p in offs.tolist():
            (length,) = struct.unpack_from("<Q", buf, p + 1)
            _, seq, log_t, pub_t = struct.unpack_from("<HIQQ", buf, p + 9)
            data = buf[p + _HEAD.itemsize:p + 9 + length]
            out.append(self._single_msg(self.base + p, ch, seq, log_t, pub_t, data))
        return out

    def _parsed(self, ch: Channel, buf: bytes, offs: np.ndarray) -> dict:
        """Sample messages written by another serializer: parsed one by one."""
        kind = ch.kind
        seqs, logs, pubs, ts, vals = [], [], [], [], []
        for p in offs.tolist():
            (length,) = struct.unpack_from("<Q", buf, p + 1)
            _, seq, log_t, pub_t = struct.unpack_from("<HIQQ", buf, p + 9)
            t, v = samples.parse_message(buf[p + _HEAD.itemsize:p + 9 + length], kind)
            seqs.append(seq)
            logs.append(log_t)
            pubs.append(pub_t)
            ts.append(t)
            vals.append(v)
        return {"pos": self.base + offs, "seq": np.array(seqs, dtype=np.uint32),
                "log": np.array(logs, dtype=np.int64), "pub": np.array(pubs, dtype=np.int64),
                "t": np.array(ts, dtype=np.int64),
                "values": np.array(vals, dtype=np.float64).reshape(len(offs), -1)}

    def _single(self, pos, cid, seq, log_t, pub_t, data) -> None:
        ch = self.channels.get(cid)
        if ch is None:
            raise InputError(f"message on unknown channel {cid}")
        self.singles.append(self._single_msg(pos, ch, seq, log_t, pub_t, data))

    @staticmethod
    def _single_msg(pos, ch: Channel, seq, log_t, pub_t, data) -> tuple[int, Message]:
        if ch.message_encoding == health.MESSAGE_ENCODING:
            doc = json.loads(data)
            return pos, Message(ch.key, log_t, pub_t, seq, doc=doc)
        return pos, Message(ch.key, log_t, pub_t, seq, raw=bytes(data))

    def messages(self) -> list[Message]:
        out = list(self.singles)
        for cid, parts in self.parts.items():
            out += _batches(self.channels[cid], parts)
        out.sort(key=lambda pm: pm[0])
        return [m for _, m in out]


def _batches(ch: Channel, parts: list[dict]) -> list[tuple[int, Message]]:
    """The batches of a v2 sample channel: runs of samples of one sequence and publish
    time with rising sensor time."""
    col = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    seq, pub, t = col["seq"], col["pub"], col["t"]
    n = len(t)
    new = np.ones(n, dtype=bool)
    new[1:] = (seq[1:] != seq[:-1]) | (pub[1:] != pub[:-1]) | (t[1:] <= t[:-1])
    starts = np.flatnonzero(new)
    ends = np.append(starts[1:], n)
    kind = ch.kind
    dt_default = int(ch.metadata.get("sample_interval_ns", "0")) or 1
    values = col["values"]
    pos, log, seq, pub, t = (col[k].tolist() for k in ("pos", "log", "seq", "pub", "t"))
    out = []
    for s, e in zip(starts.tolist(), ends.tolist(), strict=True):
        dt = t[s + 1] - t[s] if e - s > 1 else dt_default
        b = wire.Batch(kind, seq[s], t[s], dt, values[s:e], pub[s])
        out.append((pos[s], Message(ch.key, log[s], pub[s], seq[s], batch=b)))
    return out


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
