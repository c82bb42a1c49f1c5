"""Aligning a car's streams on the sensor timestamps, with a bounded jitter buffer.

All streams of a car are sampled on one sensor clock at one rate, so a sample has an
index k = (t - t_ref) / dt. A sample is released when every stream has it; when some
stream has fallen more than ``max_wait`` samples behind the newest one (it lost a
message, or stopped), the sample is released anyway and the missing values are bridged
by holding that stream's last value. Bridged samples are counted per stream.
"""

from __future__ import annotations

import numpy as np

STREAMS = ("cabin", "sledge", "actuator1", "actuator2", "travel")
WIDTHS = {"cabin": 6, "sledge": 6, "actuator1": 5, "actuator2": 5, "travel": 3}


class Aligner:
    def __init__(self, dt_ns: int, max_wait: int = 40, capacity: int = 4096):
        self.dt_ns = dt_ns
        self.max_wait = max_wait
        self.cap = capacity
        self.t_ref: int | None = None
        self.next_k: int | None = None
        self.buf = {s: np.zeros((capacity, WIDTHS[s])) for s in STREAMS}
        self.have = {s: np.zeros(capacity, bool) for s in STREAMS}
        self.newest = {s: -1 for s in STREAMS}
        self.last_value = {s: np.zeros(WIDTHS[s]) for s in STREAMS}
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
        start = (k0 + skip) % self.cap
        stop = start + n - skip
        if stop <= self.cap:  # one slice, the usual case: no index array
            self.buf[stream][start:stop] = data[skip:]
            self.have[stream][start:stop] = True
        else:
            slots = np.arange(k0 + skip, k0 + n) % self.cap
            self.buf[stream][slots] = data[skip:]
            self.have[stream][slots] = True
        self.newest[stream] = max(self.newest[stream], last)

    def release(self) -> tuple[int, dict[str, np.ndarray]] | None:
        """The next run of samples that is ready: (first index, rows per stream)."""
        if self.next_k is None:
            return None
        newest = max(self.newest.values())
        complete_to = min(self.newest.values())
        end = max(complete_to, newest - self.max_wait)
        if end < self.next_k:
            return None
        ks = np.arange(self.next_k, end + 1)
        slots = ks % self.cap
        out = {}
        for s in STREAMS:
            rows = self.buf[s][slots].copy()
            ok = self.have[s][slots]
            if not ok.all():
                # hold the last value across what is missing
                last = self.last_value[s]
                for j in range(len(ks)):
                    if ok[j]:
                        last = rows[j]
                    else:
                        rows[j] = last
                self.bridged[s] += int((~ok).sum())
            self.last_value[s] = rows[-1].copy()
            self.have[s][slots] = False
            out[s] = rows
        first = self.next_k
        self.next_k = end + 1
        return first, out

    def time_ns(self, k: int) -> int:
        return self.t_ref + k * self.dt_ns
