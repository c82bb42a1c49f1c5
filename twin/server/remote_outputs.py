"""The outputs of the cars other twin workers follow, into the server's live hub.

A server that is one worker among several (``twin serve --worker``) steps only its share
of the cars; the others' twins publish their prediction and residual on
``twin/<tower>/<car>/{predicted,residual}/imu/cabin``. :class:`RemoteOutputs` subscribes
to both, pairs each car's two batches of one block (the same first sample and length:
a twin publishes the prediction just before the residual), and appends a round's blocks
of a car to its buffer in the hub at once (measured as predicted plus residual): the
dashboard's plots, streams and comfort figures then cover every car.
What the outputs do not carry stays with the worker: the twin's inputs (a live gap
diagnosis of such a car needs a recording of it) and its pose (the 3D view shows the
server's own cars).

Every batch is checked as any consumer of the bus checks it (:class:`StreamGuard`); a
bad one is dropped and counted in ``drops``, as is a residual whose prediction never
came (``unpaired``). The outputs are taken from ring channels every ``[live]
remote_poll_s`` (:mod:`twin.bus.polled`), not in a callback per batch: a view's
buffers need no sub-millisecond latency, and a callback costs a wake-up per batch, for
the cars this server follows itself too. A channel that overflows loses its oldest
batches, which the guards count as a gap.
"""

from __future__ import annotations

from twin.bus import wire
from twin.bus.keys import TOWER_ROOT, TWIN_ROOT
from twin.bus.polled import PolledSubscriptions
from twin.bus.stream import DropLog, StreamGuard, source_of

PREDICTED, RESIDUAL = "/predicted/imu/cabin", "/residual/imu/cabin"


class RemoteOutputs:
    """Feeds ``hub`` (:class:`twin.server.live_hub.LiveHub`) with the outputs of the cars
    this server's twin does not follow (``hub.followed_here(base)`` false, ``base``:
    ``multi/<tower>/<car>``), taken every ``poll_s`` (s) from channels of ``capacity``
    batches each."""

    def __init__(self, session, hub, poll_s: float, capacity: int,
                 cars: str = f"{TWIN_ROOT}/*/*"):
        self.hub = hub
        self.drops = DropLog()
        # per output key, its car's key base and the guard of its batches
        self._keys: dict[str, tuple[str, StreamGuard]] = {}
        # per car, its predictions not paired yet, by first sample time: a round takes
        # several blocks of a car, and a block's residual may come a round after it
        self._predicted: dict[str, dict[int, wire.Batch]] = {}
        cars = cars.rstrip("/")
        # the residuals first: a twin puts a block's prediction before its residual, so
        # every residual taken has its prediction in the channel taken after it
        self._poller = PolledSubscriptions(session, [cars + RESIDUAL, cars + PREDICTED],
                                           self._on_round, poll_s, capacity,
                                           "twin-remote-outputs")

    def _checked(self, sample, suffix: str, kind: str):
        """(key, car base, batch), or None: not a remote car's, or a bad batch."""
        key = str(sample.key_expr)
        known = self._keys.get(key)
        if known is None:
            twin_base = key.removesuffix(suffix)
            base = f"{TOWER_ROOT}/{twin_base.removeprefix(TWIN_ROOT + '/')}"
            known = self._keys[key] = (base, StreamGuard(key, self.drops,
                                                         wire.KIND_BY_NAME[kind]))
        base, guard = known
        if self.hub.followed_here(base):
            return None
        # a restart: another worker took the car over, its stream starts afresh
        batch, _ = guard.receive(sample.payload.to_bytes(), source_of(sample))
        return None if batch is None else (key, base, batch)

    def _on_round(self, taken: list[list]) -> None:
        residuals, predictions = taken
        for sample in predictions:
            got = self._checked(sample, PREDICTED, "imu")
            if got is not None:
                _, base, batch = got
                self._predicted.setdefault(base, {})[batch.t0_ns] = batch
        paired: dict[str, list] = {}  # per car, its blocks of the round in time order
        for sample in residuals:
            got = self._checked(sample, RESIDUAL, "residual")
            if got is not None:
                block = self._pair(*got)
                if block is not None:
                    paired.setdefault(got[1], []).append(block)
        for base, blocks in paired.items():
            self.hub.append_outputs(base, blocks)

    def _pair(self, key: str, base: str, resid: wire.Batch):
        """(t0 ns, dt ns, predicted, residual) of the block, or None (counted) when its
        prediction never came."""
        pending = self._predicted.get(base, {})
        pred = pending.pop(resid.t0_ns, None)
        for t0 in [t for t in pending if t < resid.t0_ns]:
            del pending[t0]  # blocks whose residual was lost: they will never pair
        if pred is None or pred.data.shape != resid.data.shape:
            self.drops.add(key, "unpaired", "a residual without the prediction of its block")
            return None
        return resid.t0_ns, resid.dt_ns, pred.data, resid.data

    def close(self) -> None:
        self._poller.close()
