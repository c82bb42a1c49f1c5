"""The MCAP writer of recording format v2 (the layout: :mod:`twin.record.mcap_io`).

Times. ``log_time`` of a sample is its sensor time mapped to the Unix clock with one
offset per stream (key), fixed at the stream's first batch::

    offset = received_ns(first batch) - sensor time of that batch's newest sample
    log_time(sample) = sensor_time_ns(sample) + offset

so a stream's samples stay exactly ``dt`` apart, as on the sensor, and sit where the
recorder received them. A publisher that starts its clock again keeps the stream's
offset. ``publish_time`` is the batch header's publish time, the publisher's clock
(every sample of a batch shares it): the Unix clock for every publisher of this project
(:class:`twin.bus.stream.BatchPublisher`), so a replay sends the batches exactly as they
were. A publish time further than :data:`PUBLISH_CLOCK_TOLERANCE_NS` from the receipt
(another clock, or 0) is replaced by the receipt time. A writer with no receipt time (an
import, an offline run) takes the newest sample's mapped time, when an ideal bridge
would have sent the batch.

Chunks are zstd-compressed and closed before a batch would take them past
:data:`CHUNK_SIZE_BYTES` of uncompressed records (so a batch never spans two chunks) or
when their oldest message waited :data:`FLUSH_INTERVAL_S`; the file is handed to the OS
after each, so a writer killed mid-run loses at most about ``FLUSH_INTERVAL_S`` of data,
and the reader recovers every complete chunk, whole batches.
"""

from __future__ import annotations

import functools
import json
import struct
import time
from pathlib import Path

import numpy as np

from twin.bus import wire
from twin.errors import InputError
from twin.record import health, samples
from twin.record.context import CONTEXT_METADATA, Attachment

FORMAT_VERSION = "2"
RECORDING_METADATA = "multi-twin.recording"
PROFILE = ""  # no ROS profile: the well-known protobuf and json encodings
# A car's 5 sensor streams and the twin's 2 outputs at 1 kHz make ~0.6 MB/s of records.
CHUNK_SIZE_BYTES = 1024 * 1024
# A slower stream would fill a chunk slowly: close chunks on a timer too (the bound of
# what a killed recorder loses).
FLUSH_INTERVAL_S = 1.0
# A publish time this close to the receipt time is on the Unix clock.
PUBLISH_CLOCK_TOLERANCE_NS = 3600 * 10**9
_U64 = 0xFFFFFFFFFFFFFFFF
_HEAD = struct.Struct("<BQHIQQ")  # a message record's opcode, length, channel,
_RECORD_HEAD_BYTES = _HEAD.size      # sequence, log time, publish time: then its data


def channel_metadata(key: str, kind: wire.Kind, dt_ns: int, offset_ns: int) -> dict[str, str]:
    return {"key": key, "kind": kind.name, "format": FORMAT_VERSION,
            "channels": ",".join(kind.channels), "units": ",".join(kind.units),
            "fields": ",".join(samples.field_names(kind)),
            "sample_interval_ns": str(dt_ns), "sensor_to_unix_offset_ns": str(offset_ns)}


class RecordingWriter:
    """Writes bus batches as per-sample protobuf messages, one channel per key.

    Parameters
    ----------
    path : output file (overwritten).
    info : extra strings for the ``multi-twin.recording`` metadata record.
    attachments : files to keep in the recording (the parameter set, the scenario).
    chunk_size_bytes, flush_interval_s : when a chunk is closed and handed to the OS.
    """

    def __init__(self, path: str | Path, info: dict[str, str] | None = None,
                 attachments: list[Attachment] = (),
                 chunk_size_bytes: int = CHUNK_SIZE_BYTES,
                 flush_interval_s: float = FLUSH_INTERVAL_S):
        from mcap.writer import CompressionType, Writer
        self.path = Path(path)
        try:
            self._file = open(self.path, "wb")  # noqa: SIM115 (kept open until close())
        except OSError as exc:
            raise InputError(f"{path}: cannot write ({exc.strerror})") from None
        # chunks are closed here, between batches: the mcap writer's own limit is never hit
        self._writer = Writer(self._file, chunk_size=1 << 62,
                              compression=CompressionType.ZSTD)
        self.chunk_size_bytes = chunk_size_bytes
        self._pending_bytes = 0
        self._writer.start(profile=PROFILE, library="multi-twin")
        now = time.time_ns()
        meta = {"format": FORMAT_VERSION,
                "log_time": "sensor time mapped to Unix time, one offset per stream fixed "
                            "at its first batch (receipt minus its newest sample), ns",
                "publish_time": "the batch's publish time (publisher's Unix clock; else "
                                "the receipt time), ns",
                "sequence": "the bus batch's sequence number (samples of a batch share it)",
                "message_data": "one sample per message (protobuf, multi_twin.v2); the "
                                "twin's health as JSON",
                "created_utc_ns": str(now), **(info or {})}
        self._writer.add_metadata(RECORDING_METADATA, meta)
        for a in attachments:
            self._writer.add_attachment(now, now, a.name, a.media_type, a.data)
        if attachments:
            self._writer.add_metadata(CONTEXT_METADATA, {
                a.name: a.media_type for a in attachments})
        self._file.flush()
        self.flush_interval_s = flush_interval_s
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, wire.Kind | None, int]] = {}  # id, kind, offset
        self._pending_since: float | None = None
        self.counts: dict[str, int] = {}
        self.closed = False

    def kind_of(self, key: str) -> wire.Kind | None:
        """The kind of the channel of ``key``, once it has one."""
        entry = self._channels.get(key)
        return entry[1] if entry else None

    def _schema(self, name: str, encoding: str, data: bytes) -> int:
        if name not in self._schemas:
            self._schemas[name] = self._writer.register_schema(name, encoding, data)
            self._pending_bytes += 9 + 2 + 12 + len(name) + len(encoding) + len(data)
        return self._schemas[name]

    def _channel(self, key: str, encoding: str, sid: int, meta: dict[str, str]) -> int:
        # what the record adds to the chunk in progress: its strings and their lengths
        self._pending_bytes += 9 + 2 + 2 + 12 + len(key) + len(encoding) + 4 + sum(
            8 + len(k) + len(v) for k, v in meta.items())
        return self._writer.register_channel(key, encoding, sid, meta)

    def add(self, key: str, batch: wire.Batch, received_ns: int | None = None,
            now_s: float | None = None) -> None:
        """Append one batch, one message per sample (see the module docstring for the
        times); ``received_ns`` is the Unix time the batch arrived."""
        entry = self._channels.get(key)
        if entry is None:
            kind = batch.kind
            offset = (time.time_ns() if received_ns is None else received_ns) \
                - batch.t_end_ns
            sid = self._schema(samples.full_name(kind), samples.SCHEMA_ENCODING,
                               samples.file_descriptor_set())
            cid = self._channel(key, samples.MESSAGE_ENCODING, sid,
                                channel_metadata(key, kind, batch.dt_ns, offset))
            entry = self._channels[key] = (cid, kind, offset)
        cid, _, offset = entry
        times = batch.times_ns()
        log_times = times + offset
        if received_ns is None:
            received_ns = int(log_times[-1])
        pub = batch.publish_ns if abs(batch.publish_ns - received_ns) <= \
            PUBLISH_CLOCK_TOLERANCE_NS else received_ns
        rows = samples.encode_samples(times, batch.data)
        self._make_room(rows.size + _RECORD_HEAD_BYTES * len(rows))
        append_messages(self._writer, cid, np.maximum(log_times, 0), pub & _U64,
                        batch.seq & 0xFFFFFFFF, rows)
        self._added(key, now_s)

    def add_json(self, key: str, doc: dict, received_ns: int | None = None,
                 now_s: float | None = None) -> None:
        """Append one health object (a JSON channel, :mod:`twin.record.health`)."""
        entry = self._channels.get(key)
        if entry is None:
            sid = self._schema(health.SCHEMA_NAME, health.SCHEMA_ENCODING,
                               health.schema_bytes())
            cid = self._channel(key, health.MESSAGE_ENCODING, sid,
                                {"key": key, "kind": "health", "format": FORMAT_VERSION})
            entry = self._channels[key] = (cid, None, 0)
        t = (time.time_ns() if received_ns is None else received_ns) & _U64
        data = json.dumps(doc).encode()
        self._make_room(len(data) + _RECORD_HEAD_BYTES)
        self._writer.add_message(entry[0], log_time=t, publish_time=t, data=data)
        self._added(key, now_s)

    def _make_room(self, nbytes: int) -> None:
        """Close the chunk in progress if ``nbytes`` more would take it past the size."""
        if self._pending_bytes and self._pending_bytes + nbytes > self.chunk_size_bytes:
            self.flush()
        self._pending_bytes += nbytes

    def _added(self, key: str, now_s: float | None) -> None:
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
        if self._pending_since is not None or self._pending_bytes:
            self._writer.flush()
            self._pending_since = None
            self._pending_bytes = 0

    def close(self) -> None:
        """Finish the file (summary, indexes, footer) and close it."""
        if self.closed:
            return
        self._writer.finish()
        self._file.close()
        self.closed = True


def append_messages(writer, channel_id: int, log_times: np.ndarray, publish_time: int,
                    sequence: int, rows: np.ndarray) -> None:
    """Append the messages of one batch (``rows``: one message's data per row) to the
    chunk in progress of an :class:`mcap.writer.Writer`, as ``len(rows)`` calls of its
    ``add_message`` would, records, message index and statistics alike.

    Those calls cost ~7 us each, most of the recorder's time at 7000 samples/s; here the
    records are built with one numpy assignment. The writer's chunk builder and
    statistics are private to ``mcap`` (checked for mcap 1.x): without them, the calls.
    """
    builder = getattr(writer, "_Writer__chunk_builder", None)
    stats = getattr(writer, "_Writer__statistics", None)
    n, size = rows.shape
    if builder is None or stats is None or not hasattr(builder, "record_writer"):
        for t, row in zip(log_times.tolist(), rows, strict=True):
            writer.add_message(channel_id, log_time=t, data=row.tobytes(),
                               publish_time=publish_time, sequence=sequence)
        return
    log_times = np.asarray(log_times, dtype="<u8")  # rising: a batch's sample times
    head = np.frombuffer(_HEAD.pack(0x05, _RECORD_HEAD_BYTES - 9 + size, channel_id,
                                    sequence, 0, publish_time), dtype=np.uint8)
    rec = np.empty((n, _RECORD_HEAD_BYTES + size), dtype=np.uint8)
    rec[:, :_RECORD_HEAD_BYTES] = head
    rec[:, 15:23] = log_times.view(np.uint8).reshape(n, 8)
    rec[:, _RECORD_HEAD_BYTES:] = rows
    lo, hi = int(log_times[0]), int(log_times[-1])
    pairs = np.empty((n, 2), dtype="<u8")
    pairs[:, 0] = log_times
    pairs[:, 1] = np.arange(builder.record_writer.count,
                            builder.record_writer.count + n * rec.shape[1], rec.shape[1])
    builder.message_start_time = lo if builder.num_messages == 0 else \
        min(builder.message_start_time, lo)
    builder.message_end_time = max(builder.message_end_time, hi)
    index = builder.message_indices.get(channel_id)
    if index is None:
        index = builder.message_indices[channel_id] = _packed_index(channel_id)
    index.parts.append(pairs.tobytes())
    builder.num_messages += n
    builder.record_writer.write(rec.tobytes())
    stats.message_start_time = lo if stats.message_count == 0 else \
        min(stats.message_start_time, lo)
    stats.message_end_time = max(stats.message_end_time, hi)
    stats.channel_message_counts[channel_id] += n
    stats.message_count += n


def _packed_index(channel_id: int):
    """A message index whose (log time, offset) pairs are kept packed and written in one
    piece (``MessageIndex.write`` writes them pair by pair: as slow as the messages)."""
    index = _packed_index_class()(channel_id=channel_id, records=[])
    index.parts = []
    return index


@functools.cache
def _packed_index_class():
    from mcap.opcode import Opcode
    from mcap.records import MessageIndex

    class PackedIndex(MessageIndex):
        def write(self, stream) -> None:
            data = b"".join(self.parts) + np.array(self.records, dtype="<u8").tobytes()
            stream.start_record(Opcode.MESSAGE_INDEX)
            stream.write2(self.channel_id)
            stream.write4(len(data))
            stream.write(data)
            stream.finish_record()

    return PackedIndex
