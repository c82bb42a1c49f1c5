"""MCAP recordings of bus traffic, format v2: what a file holds, and where the code is.

Layout (readable by Foxglove, Lichtblick, PlotJuggler and the plain ``mcap`` package
with ``mcap-protobuf-support``; no sidecar files):

- one **channel per key**; ``topic`` is the zenoh key; a stream of samples has
  ``message_encoding`` ``protobuf`` and a schema of encoding ``protobuf`` named for its
  message (``multi_twin.v2.Imu``) whose data is the serialized ``FileDescriptorSet`` of
  ``twin/schemas/multi_twin/v2/samples.proto``; its ``metadata`` holds ``key``,
  ``kind``, ``format`` (2), ``channels``, ``units``, ``fields`` (in sample order),
  ``sample_interval_ns`` and ``sensor_to_unix_offset_ns``;
- every **message** of such a channel is **one sample** (:mod:`twin.record.samples`),
  its sensor-clock time in the field ``sensor_time_ns``; ``log_time`` is that time on
  the Unix clock, ``publish_time`` its batch's publish time, ``sequence`` the batch's
  sequence number (:mod:`twin.record.mcap_write` states the rules);
- the twin's **health** is a ``json`` channel with a ``jsonschema`` schema
  (:mod:`twin.record.health`);
- a metadata record ``multi-twin.recording`` says what the times mean and who wrote the
  file; the parameter set and the scenario are attachments ``params.toml`` and
  ``scenario.toml`` (``application/toml``), named in the metadata record
  ``multi-twin.context`` (:mod:`twin.record.context`);
- **zstd** chunks of about :data:`CHUNK_SIZE_BYTES`, closed at least every
  :data:`FLUSH_INTERVAL_S`, so a killed writer loses at most about that much.

Code: :mod:`twin.record.mcap_write` (:class:`RecordingWriter`),
:mod:`twin.record.mcap_read` (:func:`read_recording`, which gives the batches back
and recovers torn files), :mod:`twin.record.mcap_v1` (reading format v1, whole wire
batches per message), :mod:`twin.record.samples` (the per-sample encoding).
"""

from twin.record.mcap_read import Channel, Message, Recording, read_recording
from twin.record.mcap_write import (
    CHUNK_SIZE_BYTES,
    FLUSH_INTERVAL_S,
    FORMAT_VERSION,
    RECORDING_METADATA,
    RecordingWriter,
)

__all__ = ["CHUNK_SIZE_BYTES", "FLUSH_INTERVAL_S", "FORMAT_VERSION", "RECORDING_METADATA",
           "Channel", "Message", "Recording", "RecordingWriter", "read_recording"]
