"""The outputs of the cars other twin workers follow, into the server's live hub.

A server that is one worker among several (``twin serve --worker``) steps only its share
of the cars; the others' twins publish their prediction and residual of each block in one
batch on ``twin/<tower>/<car>/output/imu/cabin`` (:data:`twin.bus.wire.TWIN_OUTPUT`).
:class:`RemoteOutputs` subscribes to them and appends a round's blocks of a car to its
buffer in the hub at once (measured as predicted plus residual): the dashboard's plots,
streams and comfort figures then cover every car.
What the outputs do not carry stays with the worker: the twin's inputs (a live gap
diagnosis of such a car needs a recording of it) and its pose (the 3D view shows the
server's own cars).

Every batch is checked as any consumer of the bus checks it (:class:`StreamGuard`); a
bad one is dropped and counted in ``drops``. The outputs are taken from a ring channel
every ``[live] remote_poll_s`` (:mod:`twin.bus.polled`), not in a callback per batch: a
view's buffers need no sub-millisecond latency, and a callback costs a wake-up per
batch, for the cars this server follows itself too. A channel that overflows loses its
oldest batches, which the guards count as a gap.
"""

from __future__ import annotations

from twin.bus import wire
from twin.bus.keys import OUTPUT_PATH, TOWER_ROOT, TWIN_ROOT
from twin.bus.polled import PolledSubscriptions
from twin.bus.stream import DropLog, StreamGuard, source_of


class RemoteOutputs:
    """Feeds ``hub`` (:class:`twin.server.live_hub.LiveHub`) with the outputs of the cars
    this server's twin does not follow (``hub.followed_here(base)`` false, ``base``:
    ``multi/<tower>/<car>``), taken every ``poll_s`` (s) from a channel of ``capacity``
    batches."""

    def __init__(self, session, hub, poll_s: float, capacity: int,
                 cars: str = f"{TWIN_ROOT}/*/*"):
        self.hub = hub
        self.drops = DropLog()
        # per output key, its car's key base and the guard of its batches
        self._keys: dict[str, tuple[str, StreamGuard]] = {}
        self._poller = PolledSubscriptions(session, [f"{cars.rstrip('/')}/{OUTPUT_PATH}"],
                                           self._on_round, poll_s, capacity,
                                           "twin-remote-outputs")

    def _car_of(self, key: str) -> tuple[str, StreamGuard]:
        """The car's key base and the guard of output key ``key``, parsed once a key."""
        known = self._keys.get(key)
        if known is None:
            twin_base = key.removesuffix("/" + OUTPUT_PATH)
            base = f"{TOWER_ROOT}/{twin_base.removeprefix(TWIN_ROOT + '/')}"
            known = self._keys[key] = (base, StreamGuard(key, self.drops, wire.TWIN_OUTPUT))
        return known

    def _on_round(self, taken: list[list]) -> None:
        blocks: dict[str, list] = {}  # per car, its blocks of the round in time order
        for sample in taken[0]:
            base, guard = self._car_of(str(sample.key_expr))
            if self.hub.followed_here(base):
                continue
            # a restart: another worker took the car over, its stream starts afresh
            batch, _ = guard.receive(sample.payload.to_bytes(), source_of(sample))
            if batch is not None:
                blocks.setdefault(base, []).append((batch.t0_ns, batch.dt_ns, batch.data))
        for base, car_blocks in blocks.items():
            self.hub.append_outputs(base, car_blocks)

    def close(self) -> None:
        self._poller.close()
