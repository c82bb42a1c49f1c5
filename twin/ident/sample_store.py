"""The sensor samples a live identification run reads, indexed on the car's sensor clock.

Plain data, no threads and no bus: a bus adapter (:mod:`twin.server.ident_collector`)
or a test's in-process plant hands each batch to :meth:`SampleStore.add`, and the run's
protocol (:mod:`twin.ident.live_run`) reads windows of it by sample index.

Sample indices count from the first sample received (any stream); within a stream a
batch that continues the previous one within half an interval takes the next index, so
the header's rounded interval cannot drift.
"""

from __future__ import annotations

import numpy as np

# the streams a live run cannot do without: both actuators' forces (the idle one too:
# its loop answers the motion), the cabin IMU's ax, ay, az, the sledge IMU's six channels
REQUIRED = ("f1", "f2", "cabin", "sledge")

# what the speed estimate waits for before it trusts the ratio (wall seconds)
_SPEED_MIN_WALL_S = 0.5


class SampleStore:
    """The car's sensor streams a live run needs, on the sensor clock; also the travel
    speed and whether someone aborted the car."""

    def __init__(self, required: tuple[str, ...] = REQUIRED):
        self.required = required
        self.ref_t0: int | None = None
        self.dt_ns: int | None = None
        self.batches: dict[str, list[tuple[int, np.ndarray]]] = {k: [] for k in required}
        self._next: dict[str, tuple[int, int]] = {}   # stream -> (next index, next t0)
        self._end: dict[str, int] = {}
        self.last_batch_n = 10
        self.speed_m_s: float | None = None
        self.abort_seen = False
        self._first_wall_s: float | None = None
        self._first_index: int | None = None

    @property
    def fs(self) -> float:
        """The sample rate, Hz (from the first batch's interval)."""
        return 1e9 / self.dt_ns

    def add(self, name: str, t0_ns: int, dt_ns: int, data: np.ndarray, now_s: float) -> None:
        """One batch of stream ``name`` (rows: samples), received at wall time ``now_s``.
        The store keeps ``data`` itself: pass an array of the batch's own (the columns
        taken out of a decoded batch are)."""
        if self.ref_t0 is None:
            self.ref_t0, self.dt_ns = t0_ns, dt_ns
        nxt = self._next.get(name)
        if nxt is not None and abs(t0_ns - nxt[1]) * 2 < self.dt_ns:
            start = nxt[0]
        elif nxt is not None:
            start = nxt[0] + int(round((t0_ns - nxt[1]) / self.dt_ns))
        else:
            start = int(round((t0_ns - self.ref_t0) / self.dt_ns))
        n = len(data)
        self.batches[name].append((start, np.asarray(data, dtype=float)))
        self._next[name] = (start + n, t0_ns + n * dt_ns)
        self._end[name] = max(self._end.get(name, start + n), start + n)
        self.last_batch_n = n
        if self._first_wall_s is None and len(self._end) == len(self.required):
            self._first_wall_s, self._first_index = now_s, self.newest()

    def note_travel(self, speed_m_s: np.ndarray) -> None:
        """A travel batch's speed column, m/s: the largest magnitude counts."""
        self.speed_m_s = float(speed_m_s[np.argmax(np.abs(speed_m_s))])

    def newest(self) -> int | None:
        """One past the newest sample index every required stream has reached."""
        if len(self._end) < len(self.required):
            return None
        return min(self._end.values())

    def first_index(self) -> int:
        """The first sample index every required stream has."""
        return max(b[0][0] for b in self.batches.values() if b)

    def missing(self) -> list[str]:
        """The streams not heard yet (``travel`` too)."""
        return [k for k in self.required if k not in self._end] + \
            (["travel"] if self.speed_m_s is None else [])

    def speed_estimate(self, now_s: float) -> float:
        """Sensor time over wall time since the first samples (the emulator's --speed)."""
        if self._first_wall_s is None:
            return 1.0
        wall = now_s - self._first_wall_s
        if wall < _SPEED_MIN_WALL_S:
            return 1.0
        sensor = (self.newest() - self._first_index) * self.dt_ns * 1e-9
        return float(np.clip(sensor / wall, 0.1, 100.0))

    def window(self, name: str, i0: int, i1: int) -> np.ndarray:
        """Samples i0 .. i1 - 1 of a stream, NaN where none arrived. Safe to call while
        another thread adds: the lists are appended to only."""
        items = self.batches[name]
        count = len(items)
        width = items[0][1].shape[1] if count else 1
        out = np.full((max(i1 - i0, 0), width), np.nan)
        for j in range(count - 1, -1, -1):  # newest first; stops at the first before i0
            start, data = items[j]
            end = start + len(data)
            if end <= i0:
                break
            a, b = max(start, i0), min(end, i1)
            if a < b:
                out[a - i0:b - i0] = data[a - start:b - start]
        return out

    def peak_forces_N(self, actuators, cur: int, n: int) -> dict[str, float]:
        """The largest |force| of each actuator over the ``n`` samples before ``cur``."""
        out = {}
        for a in actuators:
            w = self.window(f"f{a}", cur - n, cur)[:, 0]
            if np.isfinite(w).any():
                out[f"f{a}_N"] = float(np.nanmax(np.abs(w)))
        return out
