"""The bus adapter of a live identification run's samples: a zenoh subscriber per sensor
stream of the car, and one on its car frames (a gateway that sends one a block instead
of the streams), each batch checked by :class:`~twin.bus.stream.StreamGuard`, added to
a :class:`~twin.ident.sample_store.SampleStore` under a condition the run's thread waits
on."""

from __future__ import annotations

import contextlib
import threading
import time

from twin.bus import wire
from twin.bus.keys import CarKeys
from twin.bus.stream import DropLog, StreamGuard
from twin.ident.sample_store import SampleStore

_TRAVEL = wire.KIND_BY_NAME["travel"]
_FRAME = wire.CAR_FRAME
_SPEED = 1  # the travel's channel of the speed (m/s)


class SensorCollector:
    """The car's sensor streams a live run needs, from the bus into ``store``.

    Forces of both actuators, the cabin IMU's ax, ay, az, the sledge IMU's six channels,
    the travel speed and whether someone aborted the car (see
    :class:`~twin.ident.sample_store.SampleStore`).
    """

    def __init__(self, session, keys: CarKeys, drops: DropLog):
        self.cond = threading.Condition()
        self.store = SampleStore()
        self._subs = []
        # name in the store, sensor stream, its channels kept
        streams = [("f1", "actuator1", [0]), ("f2", "actuator2", [0]),
                   ("cabin", "cabin", [0, 1, 2]), ("sledge", "sledge", [0, 1, 2, 3, 4, 5])]
        for name, stream, cols in streams:
            key = keys.sensor(stream)
            guard = StreamGuard(key, drops, wire.STREAM_KIND[stream])
            self._subs.append(session.declare_subscriber(
                key, lambda sample, n=name, g=guard, c=cols: self._on_data(n, g, c, sample)))
        tguard = StreamGuard(keys.travel, drops, _TRAVEL)
        self._subs.append(session.declare_subscriber(
            keys.travel, lambda sample: self._on_travel(tguard, sample)))
        # the same columns in a car frame: each stream's offset in it, named <stream>_<ch>
        self._frame_parts = [
            (name, [_FRAME.channels.index(
                f"{stream}_{wire.STREAM_KIND[stream].channels[c]}") for c in cols])
            for name, stream, cols in streams]
        self._frame_speed = _FRAME.channels.index(f"travel_{_TRAVEL.channels[_SPEED]}")
        fguard = StreamGuard(keys.frame, drops, _FRAME)
        self._subs.append(session.declare_subscriber(
            keys.frame, lambda sample: self._on_frame(fguard, sample)))
        self._subs.append(session.declare_subscriber(keys.abort, self._on_abort))

    def _on_data(self, name, guard, cols, sample) -> None:
        batch = guard.check(bytes(sample.payload.to_bytes()))
        if batch is None:
            return
        with self.cond:
            self.store.add(name, batch.t0_ns, batch.dt_ns, batch.data[:, cols],
                           time.monotonic())
            self.cond.notify_all()

    def _on_travel(self, guard, sample) -> None:
        batch = guard.check(bytes(sample.payload.to_bytes()))
        if batch is not None:
            with self.cond:
                self.store.note_travel(batch.data[:, _SPEED])
                self.cond.notify_all()

    def _on_frame(self, guard, sample) -> None:
        batch = guard.check(bytes(sample.payload.to_bytes()))
        if batch is None:
            return
        now = time.monotonic()
        with self.cond:
            for name, cols in self._frame_parts:
                self.store.add(name, batch.t0_ns, batch.dt_ns, batch.data[:, cols], now)
            self.store.note_travel(batch.data[:, self._frame_speed])
            self.cond.notify_all()

    def _on_abort(self, sample) -> None:
        if bytes(sample.payload.to_bytes()).strip().lower() != b"reset":
            self.store.abort_seen = True

    def newest(self) -> int | None:
        """One past the newest sample index every required stream has reached."""
        with self.cond:
            return self.store.newest()

    def missing(self) -> list[str]:
        with self.cond:
            return self.store.missing()

    def wait_first(self, timeout_s: float, stop: threading.Event) -> int | None:
        """Wait for a sample of every required stream (or ``stop``); the newest index."""
        limit = time.monotonic() + timeout_s
        with self.cond:
            while time.monotonic() < limit and not stop.is_set() \
                    and self.store.newest() is None:
                self.cond.wait(0.05)
            # the travel stream comes with the same blocks: a moment for its first batch
            self.cond.wait_for(lambda: self.store.speed_m_s is not None, 0.2)
            return self.store.newest()

    def wait_newer(self, than: int | None, timeout_s: float) -> int | None:
        """The newest index once it differs from ``than``, or after ``timeout_s``."""
        with self.cond:
            self.cond.wait_for(lambda: self.store.newest() != than, timeout_s)
            return self.store.newest()

    def close(self) -> None:
        for sub in self._subs:
            with contextlib.suppress(Exception):  # the session may be closed already
                sub.undeclare()
        self._subs = []
