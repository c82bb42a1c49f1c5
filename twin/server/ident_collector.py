"""The sensor streams of one car that a live identification run reads, collected from
the bus on the car's sensor clock (a zenoh subscriber per stream, each batch checked by
:class:`~twin.bus.stream.StreamGuard`)."""

from __future__ import annotations

import contextlib
import threading
import time

import numpy as np

from twin.bus import wire
from twin.bus.keys import CarKeys
from twin.bus.stream import DropLog, StreamGuard

_STATE = wire.KIND_BY_NAME["actuator_state"]
_IMU = wire.KIND_BY_NAME["imu"]
_TRAVEL = wire.KIND_BY_NAME["travel"]


class SensorCollector:
    """The car's sensor streams a live run needs, on the sensor clock.

    Forces of both actuators (the idle one too: its loop answers the motion), the cabin
    IMU's ax, ay, az, the sledge IMU's six channels (the motion the car's bearing sits
    on), the travel speed and whether someone aborted the car.
    Sample indices count from the first sample received (any stream); within a stream a
    batch that continues the previous one within half an interval takes the next index.
    """

    REQUIRED = ("f1", "f2", "cabin", "sledge")

    def __init__(self, session, keys: CarKeys, drops: DropLog):
        self.cond = threading.Condition()
        self.ref_t0: int | None = None
        self.dt_ns: int | None = None
        self.batches: dict[str, list[tuple[int, np.ndarray]]] = {k: [] for k in self.REQUIRED}
        self._next: dict[str, tuple[int, int]] = {}   # stream -> (next index, next t0)
        self._end: dict[str, int] = {}
        self.last_batch_n = 10
        self.speed_m_s: float | None = None
        self.abort_seen = False
        self._first_wall: float | None = None
        self._first_index: int | None = None
        self._subs = []
        streams = [("f1", keys.actuator_state(1), _STATE, [0]),
                   ("f2", keys.actuator_state(2), _STATE, [0]),
                   ("cabin", keys.imu("cabin"), _IMU, [0, 1, 2]),
                   ("sledge", keys.imu("sledge"), _IMU, [0, 1, 2, 3, 4, 5])]
        for name, key, kind, cols in streams:
            guard = StreamGuard(key, drops, kind)
            self._subs.append(session.declare_subscriber(
                key, lambda sample, n=name, g=guard, c=cols: self._on_data(n, g, c, sample)))
        tguard = StreamGuard(keys.travel, drops, _TRAVEL)
        self._subs.append(session.declare_subscriber(
            keys.travel, lambda sample: self._on_travel(tguard, sample)))
        self._subs.append(session.declare_subscriber(keys.abort, self._on_abort))

    @property
    def fs(self) -> float:
        return 1e9 / self.dt_ns

    def _on_data(self, name, guard, cols, sample) -> None:
        batch = guard.check(bytes(sample.payload.to_bytes()))
        if batch is None:
            return
        with self.cond:
            if self.ref_t0 is None:
                self.ref_t0, self.dt_ns = batch.t0_ns, batch.dt_ns
            nxt = self._next.get(name)
            if nxt is not None and abs(batch.t0_ns - nxt[1]) * 2 < self.dt_ns:
                start = nxt[0]
            elif nxt is not None:
                start = nxt[0] + int(round((batch.t0_ns - nxt[1]) / self.dt_ns))
            else:
                start = int(round((batch.t0_ns - self.ref_t0) / self.dt_ns))
            self.batches[name].append((start, batch.data[:, cols].copy()))
            self._next[name] = (start + batch.n, batch.t0_ns + batch.n * batch.dt_ns)
            self._end[name] = max(self._end.get(name, start + batch.n), start + batch.n)
            self.last_batch_n = batch.n
            if self._first_wall is None and len(self._end) == len(self.REQUIRED):
                self._first_wall, self._first_index = time.monotonic(), self._common()
            self.cond.notify_all()

    def _on_travel(self, guard, sample) -> None:
        batch = guard.check(bytes(sample.payload.to_bytes()))
        if batch is not None:
            v = batch.data[:, 1]
            self.speed_m_s = float(v[np.argmax(np.abs(v))])

    def _on_abort(self, sample) -> None:
        if bytes(sample.payload.to_bytes()).strip().lower() != b"reset":
            self.abort_seen = True

    def _common(self) -> int | None:
        if len(self._end) < len(self.REQUIRED):
            return None
        return min(self._end.values())

    def newest(self) -> int | None:
        """One past the newest sample index every required stream has reached."""
        with self.cond:
            return self._common()

    def first_index(self) -> int:
        """The first sample index every required stream has."""
        with self.cond:
            return max(b[0][0] for b in self.batches.values() if b)

    def missing(self) -> list[str]:
        with self.cond:
            return [k for k in self.REQUIRED if k not in self._end] + \
                (["travel"] if self.speed_m_s is None else [])

    def wait_first(self, timeout_s: float, stop: threading.Event) -> int | None:
        limit = time.monotonic() + timeout_s
        while time.monotonic() < limit and not stop.is_set():
            with self.cond:
                if self._common() is not None:
                    break
                self.cond.wait(0.05)
        # the travel stream comes with the same blocks: a moment for its first batch
        t_travel = time.monotonic() + 0.2
        while self.speed_m_s is None and time.monotonic() < t_travel:
            time.sleep(0.01)
        return self.newest()

    def wait_newer(self, than: int | None, timeout_s: float) -> int | None:
        with self.cond:
            self.cond.wait_for(lambda: self._common() != than, timeout_s)
            return self._common()

    def speed_estimate(self) -> float:
        """Sensor time over wall time since the first samples (the emulator's --speed)."""
        with self.cond:
            if self._first_wall is None:
                return 1.0
            wall = time.monotonic() - self._first_wall
            sensor = (self._common() - self._first_index) * self.dt_ns * 1e-9
        if wall < 0.5:
            return 1.0
        return float(np.clip(sensor / wall, 0.1, 100.0))

    def window(self, name: str, i0: int, i1: int) -> np.ndarray:
        """Samples i0 .. i1 - 1 of a stream, NaN where none arrived."""
        items = self.batches[name]  # appended to only: indexing it needs no lock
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

    def close(self) -> None:
        for sub in self._subs:
            with contextlib.suppress(Exception):  # the session may be closed already
                sub.undeclare()
        self._subs = []
