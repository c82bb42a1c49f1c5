"""Recording and replay of bus traffic: MCAP files, the recorder, the replayer, CSV.

- :mod:`twin.record.mcap_io`: the MCAP layout, :class:`RecordingWriter` (small chunks)
  and :func:`read_recording` (finished files, and recovery of torn ones);
- :mod:`twin.record.recorder`: ``twin record``;
- :mod:`twin.record.replayer`: ``twin replay``;
- :mod:`twin.record.csv_io`: CSV interchange import and export;
- :mod:`twin.record.cli`: the command-line wiring.
"""

from twin.record.mcap_io import Recording, RecordingWriter, read_recording

__all__ = ["Recording", "RecordingWriter", "read_recording"]
