"""The outputs of the cars other twin workers follow, into the server's live hub.

A server that is one worker among several (``twin serve --worker``) steps only its share
of the cars; the others' twins publish their prediction and residual on
``twin/<tower>/<car>/{predicted,residual}/imu/cabin``. :class:`RemoteOutputs` subscribes
to both, pairs each car's two batches of one block (the same first sample and length:
a twin publishes the prediction just before the residual), and appends them to the
car's buffer in the hub (measured as predicted plus residual): the dashboard's plots,
streams and comfort figures then cover every car.
What the outputs do not carry stays with the worker: the twin's inputs (a live gap
diagnosis of such a car needs a recording of it) and its pose (the 3D view shows the
server's own cars).

Every batch is checked as any consumer of the bus checks it (:class:`StreamGuard`); a
bad one is dropped and counted in ``drops``, as is a residual whose prediction never
came (``unpaired``).
"""

from __future__ import annotations

import threading

from twin.bus import wire
from twin.bus.keys import TOWER_ROOT, TWIN_ROOT
from twin.bus.stream import DropLog, StreamGuard, source_of

PREDICTED, RESIDUAL = "/predicted/imu/cabin", "/residual/imu/cabin"


class RemoteOutputs:
    """Feeds ``hub`` (:class:`twin.server.live_hub.LiveHub`) with the outputs of the cars
    this server's twin does not follow (``hub.followed_here(base)`` false, ``base``:
    ``multi/<tower>/<car>``)."""

    def __init__(self, session, hub, cars: str = f"{TWIN_ROOT}/*/*"):
        self.hub = hub
        self.drops = DropLog()
        self._guards: dict[str, StreamGuard] = {}
        self._predicted: dict[str, wire.Batch] = {}
        self._lock = threading.Lock()
        cars = cars.rstrip("/")
        self._subs = [session.declare_subscriber(cars + PREDICTED, self._on_predicted),
                      session.declare_subscriber(cars + RESIDUAL, self._on_residual)]

    def _checked(self, sample, suffix: str, kind: str):
        """(car base, batch), or None: not a remote car's, or a bad batch."""
        key = str(sample.key_expr)
        twin_base = key.removesuffix(suffix)
        base = f"{TOWER_ROOT}/{twin_base.removeprefix(TWIN_ROOT + '/')}"
        if self.hub.followed_here(base):
            return None
        source = source_of(sample)
        with self._lock:
            guard = self._guards.get(key)
            if guard is None:
                guard = self._guards[key] = StreamGuard(key, self.drops,
                                                        wire.KIND_BY_NAME[kind])
            # a restart: another worker took the car over, its stream starts afresh
            batch, _ = guard.receive(sample.payload.to_bytes(), source)
        return None if batch is None else (base, batch)

    def _on_predicted(self, sample) -> None:
        got = self._checked(sample, PREDICTED, "imu")
        if got is not None:
            base, batch = got
            with self._lock:
                self._predicted[base] = batch

    def _on_residual(self, sample) -> None:
        got = self._checked(sample, RESIDUAL, "residual")
        if got is None:
            return
        base, resid = got
        with self._lock:
            pred = self._predicted.pop(base, None)
        if pred is None or pred.t0_ns != resid.t0_ns or pred.data.shape != resid.data.shape:
            self.drops.add(str(sample.key_expr), "unpaired",
                           "a residual without the prediction of its block")
            return
        self.hub.append_outputs(base, resid.t0_ns, resid.dt_ns, pred.data, resid.data)
