"""Aligning a car's streams on the sensor timestamps, with a bounded jitter buffer.

All streams of a car are sampled on one sensor clock at one rate, so a sample has an
index k = (t - t_ref) / dt. A sample is released when every stream has it; when some
stream has fallen more than ``max_wait`` samples behind the newest one (it lost a
message, or stopped), the sample is released anyway and the missing values are bridged
by holding that stream's last value. Bridged samples are counted per stream.

A car frame (:data:`twin.bus.wire.CAR_FRAME`, stream :data:`FRAME`) brings every stream's
samples of a block at once: one write of all columns.
"""

from __future__ import annotations

import numpy as np

from twin.bus import wire

# the car's sensor streams and their channels, in the order a car frame has them
STREAMS = tuple(wire.SENSOR_STREAM_KINDS)
WIDTHS = {s: len(wire.KIND_BY_NAME[k].channels) for s, k in wire.SENSOR_STREAM_KINDS.items()}
# a released block holds every stream side by side: its columns of each stream
COLUMNS = {}
_first = 0
for _s in STREAMS:
    COLUMNS[_s] = slice(_first, _first + WIDTHS[_s])
    _first += WIDTHS[_s]
N_COLUMNS = _first
STREAM_INDEX = {s: i for i, s in enumerate(STREAMS)}
FRAME = wire.CAR_FRAME_STREAM  # every stream's columns, in STREAMS order
COLUMNS[FRAME] = slice(0, N_COLUMNS)
STREAM_INDEX[FRAME] = slice(0, len(STREAMS))


class Aligner:
    def __init__(self, dt_ns: int, max_wait: int = 40, capacity: int = 4096):
        self.dt_ns = dt_ns
        self.max_wait = max_wait
        self.cap = capacity
        self.t_ref: int | None = None
        self.next_k: int | None = None
        # one ring for all streams, so a release is one copy
        self.buf = np.zeros((capacity, N_COLUMNS))
        self.have = np.zeros((capacity, len(STREAMS)), bool)
        self.newest = [-1] * len(STREAMS)
        self.last_row = np.zeros(N_COLUMNS)
        self.bridged = {s: 0 for s in STREAMS}
        self.late = 0

    def index(self, t_ns: int) -> int:
        return int(round((t_ns - self.t_ref) / self.dt_ns))

    def add(self, stream: str, t0_ns: int, data: np.ndarray) -> None:
        if self.t_ref is None:
            self.t_ref = t0_ns
            self.next_k = 0
        k0 = self.index(t0_ns)
        n = len(data)
        if k0 + n <= self.next_k:
            self.late += 1  # already released (bridged) without it
            return
        skip = max(0, self.next_k - k0)
        last = k0 + n - 1
        if skip < n and last - self.next_k >= self.cap:
            raise OverflowError("aligner capacity exceeded")
        si = STREAM_INDEX[stream]
        cols = COLUMNS[stream]
        start = (k0 + skip) % self.cap
        stop = start + n - skip
        if stop <= self.cap:  # one slice, the usual case: no index array
            self.buf[start:stop, cols] = data[skip:]
            self.have[start:stop, si] = True
        else:
            slots = np.arange(k0 + skip, k0 + n) % self.cap
            self.buf[slots, cols] = data[skip:]
            self.have[slots, si] = True
        if stream == FRAME:
            self.newest = [max(v, last) for v in self.newest]
        elif last > self.newest[si]:
            self.newest[si] = last

    def release(self) -> tuple[int, np.ndarray] | None:
        """The next run of samples that is ready: (first index, rows with every stream's
        columns, :data:`COLUMNS`)."""
        if self.next_k is None:
            return None
        end = max(min(self.newest), max(self.newest) - self.max_wait)
        if end < self.next_k:
            return None
        start = self.next_k % self.cap
        stop = start + end + 1 - self.next_k
        slots = slice(start, stop) if stop <= self.cap else \
            np.arange(self.next_k, end + 1) % self.cap
        rows = self.buf[slots].copy()
        ok = self.have[slots]
        if not ok.all():
            self._bridge(rows, ok)
        self.last_row = rows[-1].copy()
        self.have[slots] = False
        first = self.next_k
        self.next_k = end + 1
        return first, rows

    def _bridge(self, rows: np.ndarray, ok: np.ndarray) -> None:
        """Hold each stream's last value across the samples it is missing."""
        for si, s in enumerate(STREAMS):
            have = ok[:, si]
            if have.all():
                continue
            cols = COLUMNS[s]
            last = self.last_row[cols]
            for j in range(len(rows)):
                if have[j]:
                    last = rows[j, cols]
                else:
                    rows[j, cols] = last
            self.bridged[s] += int((~have).sum())

    def time_ns(self, k: int) -> int:
        return self.t_ref + k * self.dt_ns
