"""What the server keeps of the live twin: per car, the recent cabin acceleration
(measured and predicted), the newest pose for the 3D view, and the browser streams.

The twin's worker thread appends (:meth:`LiveHub.on_output`); HTTP handlers and
WebSocket loops read. Each car's samples go into a ring of ``buffer_s`` seconds; a
reader keeps a cursor (a running sample count), so a slow browser skips ahead and is
told how many samples it missed instead of holding the twin up.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from twin.live.car import TwinOutput


class SampleRing:
    """The last ``capacity`` rows of a stream, addressed by a running sample count."""

    def __init__(self, capacity: int, width: int, dtype=np.float32):
        self.capacity = capacity
        self.data = np.zeros((capacity, width), dtype=dtype)
        self.total = 0  # samples ever appended

    def append(self, rows: np.ndarray) -> None:
        rows = rows[-self.capacity:]
        n = len(rows)
        start = self.total % self.capacity
        first = min(n, self.capacity - start)
        self.data[start:start + first] = rows[:first]
        self.data[:n - first] = rows[first:]
        self.total += n

    @property
    def oldest(self) -> int:
        return max(0, self.total - self.capacity)

    def read(self, begin: int, end: int | None = None) -> np.ndarray:
        """Rows ``begin`` to ``end`` (running counts, clipped to what the ring holds)."""
        end = self.total if end is None else min(end, self.total)
        begin = max(begin, self.oldest)
        if end <= begin:
            return self.data[:0].copy()
        idx = np.arange(begin, end) % self.capacity
        return self.data[idx]


@dataclass
class CarPose:
    """The newest state of one car, for the 3D view."""

    t_s: float
    x: np.ndarray  # frame q (3, rad) and q' (3, rad/s)
    sledge_q: np.ndarray  # x, y, z (m), alpha, beta, gamma (rad)
    forces_N: np.ndarray
    stroke_m: np.ndarray
    travel: np.ndarray  # s (m), v (m/s), a (m/s^2)
    residual_mps2: np.ndarray  # cabin IMU, last sample, sensor axes


class CarBuffer:
    """One car: time, measured and predicted cabin specific force (ax, ay, az)."""

    def __init__(self, capacity: int, fs_hz: float):
        self.fs_hz = fs_hz
        self.t_s = SampleRing(capacity, 1, np.float64)
        self.measured = SampleRing(capacity, 3)
        self.predicted = SampleRing(capacity, 3)
        self.pose: CarPose | None = None
        self.lock = threading.Lock()

    def append(self, out: TwinOutput) -> None:
        n = len(out.measured)
        t = (out.t0_ns + out.dt_ns * np.arange(n)) * 1e-9
        with self.lock:
            self.t_s.append(t[:, None])
            self.measured.append(out.measured[:, :3])
            self.predicted.append(out.predicted[:, :3])
            self.pose = CarPose(float(t[-1]), out.x_end, out.sledge_q_end, out.forces_end_N,
                                out.stroke_end_m, out.travel_end, out.residual[-1, :3])

    @property
    def total(self) -> int:
        return self.t_s.total

    def window(self, begin: int, end: int | None = None):
        """(t_s, measured, predicted) from running count ``begin``; and where it began."""
        with self.lock:
            begin = max(begin, self.t_s.oldest)
            end = self.total if end is None else end
            return (begin, self.t_s.read(begin, end)[:, 0], self.measured.read(begin, end),
                    self.predicted.read(begin, end))

    def last_seconds(self, window_s: float):
        n = int(round(window_s * self.fs_hz))
        return self.window(self.total - n)[1:]


class LiveHub:
    """The cars the twin follows, as the server shows them."""

    def __init__(self, buffer_s: float):
        self.buffer_s = buffer_s
        self.cars: dict[str, CarBuffer] = {}
        self.lock = threading.Lock()

    def on_output(self, car: str, out: TwinOutput) -> None:
        buf = self.cars.get(car)
        if buf is None:
            fs_hz = 1e9 / out.dt_ns
            with self.lock:
                buf = self.cars.setdefault(car, CarBuffer(int(self.buffer_s * fs_hz), fs_hz))
        buf.append(out)

    def car(self, name: str) -> CarBuffer:
        """The buffer of ``tower/car`` (or the key base ``multi/tower/car``)."""
        key = name if name.startswith("multi/") else f"multi/{name}"
        if key not in self.cars:
            raise KeyError(name)
        return self.cars[key]


def block_means(x: np.ndarray, m: int) -> np.ndarray:
    """Means of consecutive blocks of ``m`` rows (a cheap anti-alias for the browser)."""
    n = len(x) // m
    return x[:n * m].reshape(n, m, *x.shape[1:]).mean(axis=1)


def car_name(key_base: str) -> str:
    """``multi/rottweil/car1`` -> ``rottweil/car1`` (the name the API uses)."""
    return key_base.removeprefix("multi/")
