"""Recording and replay of bus traffic: MCAP files, the recorder, the replayer, CSV.

- :mod:`twin.record.mcap_io`: the MCAP layout (format v2) and where its code is:
  :mod:`~twin.record.mcap_write` (:class:`RecordingWriter`), :mod:`~twin.record.mcap_read`
  (:func:`read_recording`: finished files, recovery of torn ones, format v1 too through
  :mod:`~twin.record.mcap_v1`), :mod:`~twin.record.samples` (one protobuf message per
  sample), :mod:`~twin.record.health` (the twin's health, JSON) and
  :mod:`~twin.record.context` (the parameter set and scenario attachments);
- :mod:`twin.record.recorder`: ``twin record``;
- :mod:`twin.record.replayer`: ``twin replay``;
- :mod:`twin.record.csv_io`: CSV interchange import and export;
- :mod:`twin.record.cli`: the command-line wiring.
"""

from twin.record.mcap_io import Recording, RecordingWriter, read_recording

__all__ = ["Recording", "RecordingWriter", "read_recording"]
