"""What the server keeps of the live twin: per car, the recent cabin acceleration
(measured, predicted and the twin's residual), the raw inputs a gap diagnosis needs (the
full cabin IMU, the sledge IMU, forces, travel), the newest pose for the 3D view, and the
browser streams.

The hub is also the API's one source of cars (:meth:`LiveHub.entries`): the cars this
server's twin follows, with their health, and those other workers follow, as their
health on the bus says (:class:`twin.live.fleet.FleetWatch`).

The twin's worker thread appends (:meth:`LiveHub.on_output`); HTTP handlers and
WebSocket loops read. Each car's samples go into a ring of ``buffer_s`` seconds; a
reader keeps a cursor (a running sample count), so a slow browser skips ahead and is
told how many samples it missed instead of holding the twin up.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import numpy as np

from twin.bus import wire
from twin.bus.keys import CarKeys
from twin.errors import InputError
from twin.live.car import N_INPUTS, TwinOutput

# the columns of a car's ring (float32), one append a block: the cabin IMU measured (6)
# and the twin's inputs (sledge IMU 6, forces 2, travel 3), which a gap diagnosis of a
# live window reads; the predicted and residual cabin specific force (3 each)
GAP_WIDTH = 6 + N_INPUTS
PREDICTED = slice(GAP_WIDTH, GAP_WIDTH + 3)
RESIDUAL = slice(GAP_WIDTH + 3, GAP_WIDTH + 6)
ROW_WIDTH = GAP_WIDTH + 6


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
        # at most two contiguous pieces: slices copy several times faster than an index
        # array (a two-minute gap window is 120 000 rows, read under the car's lock)
        b, e = begin % self.capacity, (end - 1) % self.capacity + 1
        if b < e:
            return self.data[b:e].copy()
        return np.concatenate([self.data[b:], self.data[:e]])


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
    """One car: time, measured and predicted cabin specific force (ax, ay, az), the
    residual as the twin computed it, and the rows a gap diagnosis reads
    (:meth:`gap_data`)."""

    def __init__(self, capacity: int, fs_hz: float, name: str = ""):
        self.fs_hz = fs_hz
        self.name = name
        self.t_s = SampleRing(capacity, 1, np.float64)
        # float32 is ample: IMU noise is far above its 1e-6 m/s^2 step at 9.81, and a travel
        # position of 500 m keeps 3e-5 m (force ripple's pole pitch is 24 mm)
        self.rows = SampleRing(capacity, ROW_WIDTH)
        self.pose: CarPose | None = None
        # its newest block came from another worker's outputs on the bus, without inputs
        self.remote = False
        self.lock = threading.Lock()

    def append(self, out: TwinOutput) -> None:
        pose = CarPose(out.t_end_ns * 1e-9, out.x_end, out.sledge_q_end, out.forces_end_N,
                       out.stroke_end_m, out.travel_end, out.residual[-1, :3])
        t_s = (out.t0_ns + out.dt_ns * np.arange(len(out.measured))) * 1e-9
        self.append_rows(t_s, out.predicted, out.residual, out.measured, out.inputs, pose)
        self.remote = False

    def append_rows(self, t_s: np.ndarray, predicted: np.ndarray, residual: np.ndarray,
                    measured: np.ndarray, inputs: np.ndarray | None = None,
                    pose: CarPose | None = None) -> None:
        """Samples at times ``t_s`` (n,) in s, one block or several: predicted, residual
        and measured cabin IMU (n, 6), the twin's inputs (n, 11; None: not known here,
        nothing to diagnose from) and the pose at their end (None: the one before
        stays)."""
        n = len(measured)
        rows = np.empty((n, ROW_WIDTH), np.float32)
        rows[:, :6] = measured
        if inputs is not None and inputs.shape == (n, N_INPUTS):
            rows[:, 6:GAP_WIDTH] = inputs
        else:
            rows[:, 6:GAP_WIDTH] = np.nan
        rows[:, PREDICTED] = predicted[:, :3]
        rows[:, RESIDUAL] = residual[:, :3]
        with self.lock:
            self.t_s.append(t_s[:, None])
            self.rows.append(rows)
            if pose is not None:
                self.pose = pose

    @property
    def car(self) -> str:
        """``tower/car`` of the key base this buffer was made for ("" if none)."""
        return CarKeys.parse(self.name).name if self.name else ""

    @property
    def total(self) -> int:
        return self.t_s.total

    def window(self, begin: int, end: int | None = None):
        """(begin, t_s, measured, predicted, residual) from running count ``begin``,
        clipped to what the rings hold (``begin`` says where it began)."""
        with self.lock:
            begin = max(begin, self.t_s.oldest)
            end = self.total if end is None else end
            t, rows = self.t_s.read(begin, end)[:, 0], self.rows.read(begin, end)
        return begin, t, rows[:, :3], rows[:, PREDICTED], rows[:, RESIDUAL]

    def last_seconds(self, window_s: float):
        """(t_s, measured, predicted, residual) of the last ``window_s`` seconds."""
        n = int(round(window_s * self.fs_hz))
        return self.window(self.total - n)[1:]

    def gap_data(self, window_s: float):
        """The last ``window_s`` seconds as a :class:`twin.gap.data.GapData` (float64),
        from the newest stretch without a break in time: a twin restarted on new
        parameters (or a replay restarted) leaves a jump the diagnosis must not span."""
        from twin.gap.data import GapData
        n = int(round(window_s * self.fs_hz))
        with self.lock:
            begin = max(self.total - n, self.t_s.oldest)
            t = self.t_s.read(begin)[:, 0]
            rows = self.rows.read(begin)
        rows = rows[:, :GAP_WIDTH].astype(np.float64)
        dt = 1.0 / self.fs_hz
        # a row is a break after a jump in time or when its inputs are missing (NaN)
        bad = np.zeros(len(t), bool)
        bad[1:] = np.abs(np.diff(t) - dt) > 0.5 * dt
        bad |= ~np.isfinite(rows).all(axis=1)
        if bad.any():
            last = int(np.flatnonzero(bad)[-1])
            keep = last + 1 if not np.isfinite(rows[last]).all() else last
            t, rows = t[keep:], rows[keep:]
        name = self.car
        return GapData(t_s=t, fs_hz=self.fs_hz, cabin=rows[:, :6], sledge=rows[:, 6:12],
                       forces_N=rows[:, 12:14], travel=rows[:, 14:17], source=f"live {name}",
                       car=name or None)


class LiveHub:
    """The cars the twin follows, as the server shows them."""

    def __init__(self, buffer_s: float):
        self.buffer_s = buffer_s
        self.cars: dict[str, CarBuffer] = {}
        self.lock = threading.Lock()
        self.local = None   # twin.live.runner.LiveTwin: this server's twin (or None)
        self.worker = None  # twin.live.worker.Worker whose twin ``local`` is (or None)
        self.fleet = None   # twin.live.fleet.FleetWatch: the health other workers publish

    def follow(self, local, worker=None, fleet=None) -> None:
        """The twin whose outputs come here, the worker that runs it, the bus's view of
        the other workers."""
        self.local, self.worker, self.fleet = local, worker, fleet

    # -- who follows each car ------------------------------------------------------------
    def followed_here(self, base: str) -> bool:
        """Whether this server's twin follows car ``base`` (``multi/<tower>/<car>``): a
        worker's share, or every car its twin has seen."""
        if self.worker is not None:
            return base in self.worker.owned
        return self.local is not None and self.local.has_car(base)

    def entries(self) -> list[dict]:
        """The ``/api/cars`` entries: this server's cars, then the others'."""
        here = self.local.healths() if self.local is not None else {}
        entries = [self._local(base, h) for base, h in here.items()]
        return entries + list(self.remote_entries(set(here)).values())

    def local_entry(self, base: str) -> dict:
        """The entry of a car this server's twin has (KeyError if it has none)."""
        if self.local is None or not self.local.has_car(base):
            raise KeyError(base)
        return self._local(base, self.local.healths()[base])

    def remote_entries(self, here: set[str] = frozenset()) -> dict[str, dict]:
        """The cars other workers follow, by key base, as their health says (the newest
        health's ``stale_s`` plus its age); not those in ``here``. A field of the wrong
        type (the bus is open to anyone) is shown as missing, never an error."""
        if self.fleet is None:
            return {}
        me = self.worker.id if self.worker is not None else None
        out = {}
        for twin_base, (h, age_s) in self.fleet.healths().items():
            try:
                keys = CarKeys.parse(twin_base)
            except InputError:  # a health under a name no car can have: not a car
                continue
            worker = _text(h.get("worker"))
            if keys.base in here or worker is None or worker == me:
                continue  # ours (or our last word on a car just handed on), or no worker's
            stale = h.get("stale_s")
            out[keys.base] = self._entry(
                keys.base, h, _text(h.get("status")) or "running", _text(h.get("reason")),
                (stale if isinstance(stale, (int, float)) else 0.0) + age_s, worker, False)
        return out

    def _local(self, base: str, h: dict) -> dict:
        return self._entry(base, h, h["status"], h["reason"], h["stale_s"], h.get("worker"),
                           True)

    def _entry(self, base: str, health: dict, status: str, reason: str | None,
               stale_s: float, worker: str | None, here: bool) -> dict:
        buf = self.cars.get(base)
        return {"car": CarKeys.parse(base).name, "status": status, "reason": reason,
                "health": health, "stale_s": stale_s,
                "samples_buffered": 0 if buf is None else min(buf.total, buf.t_s.capacity),
                "fs_hz": None if buf is None else buf.fs_hz, "worker": worker,
                "params_version": _params_version(health), "followed_here": here}

    # -- the buffers ---------------------------------------------------------------------

    def on_output(self, car: str, out: TwinOutput) -> None:
        """An output of the server's own twin (``car``: the key base)."""
        self._buffer(car, out.dt_ns).append(out)

    def append_outputs(self, car: str, blocks: list[tuple[int, int, np.ndarray]]) -> None:
        """Blocks of a car another worker follows, in time order: (t0 ns, dt ns, the
        twin's output (n, 12): predicted then residual, :data:`twin.bus.wire.TWIN_OUTPUT`)
        from the bus (measured is their sum), without the twin's inputs or pose
        (:mod:`twin.server.remote_outputs`). One append for all of them: a view takes
        several blocks of a car a round."""
        dt_ns = blocks[0][1]
        buf = self._buffer(car, dt_ns)
        t_s = np.concatenate([t0 + dt * np.arange(len(out)) for t0, dt, out in blocks]) * 1e-9
        outputs = np.concatenate([out for _, _, out in blocks])
        predicted = outputs[:, wire.OUTPUT_PREDICTED]
        residual = outputs[:, wire.OUTPUT_RESIDUAL]
        buf.append_rows(t_s, predicted, residual, predicted + residual)
        buf.remote = True

    def _buffer(self, car: str, dt_ns: int) -> CarBuffer:
        buf = self.cars.get(car)
        if buf is None:
            fs_hz = 1e9 / dt_ns
            with self.lock:
                buf = self.cars.setdefault(car, CarBuffer(int(self.buffer_s * fs_hz), fs_hz,
                                                          car))
        return buf

    def car(self, name: str) -> CarBuffer:
        """The buffer of ``tower/car`` (or a key base of it); KeyError if there is none."""
        try:
            key = CarKeys.parse(name).base
        except InputError:
            raise KeyError(name) from None
        if key not in self.cars:
            raise KeyError(name)
        return self.cars[key]


def _text(value) -> str | None:
    return value if isinstance(value, str) else None


def _params_version(health: dict) -> int | None:
    """The server's version number of the set the car's twin runs, as its health says
    (None: unknown, or the worker's own file)."""
    ident = health.get("params")
    version = ident.get("version") if isinstance(ident, dict) else None
    return version if isinstance(version, int) and not isinstance(version, bool) else None


def block_means(x: np.ndarray, m: int) -> np.ndarray:
    """Means of consecutive blocks of ``m`` rows (a cheap anti-alias for the browser)."""
    n = len(x) // m
    return x[:n * m].reshape(n, m, *x.shape[1:]).mean(axis=1)
