"""``twin bridge``: the tower-side process between the data-acquisition unit and zenoh.

It receives sensor batches as UDP datagrams, one ``multi_twin.v2.SampleBatch`` each
(:mod:`twin.tower.udp`), and publishes each on its stream's key of the car. A datagram
longer than the limit (``oversize``), one that is not a valid batch of a known stream
(``malformed``), lost datagrams (a jump in a stream's sequence numbers) and reordered
ones (a number already passed: dropped, since the twin would refuse time going
backwards) are counted per stream and reported; the first of each kind is logged with
its sender.
"""

from __future__ import annotations

import logging
import threading
from collections import Counter

from twin.bus import wire
from twin.bus.keys import CarKeys
from twin.bus.session import load_bus_config
from twin.bus.stream import BatchPublisher, announce_car
from twin.tower import udp

log = logging.getLogger("twin.bridge")


class Bridge:
    """Parameters
    ----------
    session : the zenoh session to publish on.
    keys : the car's keys.
    bind : (host, port) to listen on; None: ``[bridge] bind`` of ``config/bus.toml``.
    max_datagram_bytes : longer datagrams are dropped; None: ``[bridge]
        max_datagram_bytes``.
    where : where ``bind`` comes from, for the error when it cannot be listened on.
    """

    def __init__(self, session, keys: CarKeys, bind: tuple[str, int] | None = None,
                 max_datagram_bytes: int | None = None, where: str = "[bridge] bind"):
        if bind is None or max_datagram_bytes is None:
            cfg = load_bus_config()
            if bind is None:
                bind = udp.parse_address(cfg.bridge_bind, "[bridge] bind")
            if max_datagram_bytes is None:
                max_datagram_bytes = cfg.bridge_max_datagram_bytes
        self.keys = keys
        self.max_datagram_bytes = udp.check_datagram_limit(
            max_datagram_bytes, "[bridge] max_datagram_bytes")
        self.sock = udp.listening_socket(*bind, where)
        self.sock.settimeout(0.2)
        self.publishers = {name: BatchPublisher(session, keys.sensor(name), kind)
                           for name, kind in wire.STREAM_KIND.items()}
        self.token = announce_car(session, keys.base)
        self.expected: dict[str, int] = {}
        self.counts = Counter()

    @property
    def address(self):
        return self.sock.getsockname()

    def handle(self, datagram: bytes, sender=None) -> None:
        """Publish one datagram's batch, or count (and log the first of) its fault."""
        if len(datagram) > self.max_datagram_bytes:
            self._drop("oversize", sender, f"more than {self.max_datagram_bytes} bytes "
                       f"([bridge] max_datagram_bytes)")
            return
        try:
            batch = wire.decode(datagram)
            name = self._stream_of(batch)
        except wire.WireError as exc:
            self._drop("malformed", sender, str(exc))
            return
        seq = batch.seq
        exp = self.expected.get(name)
        if exp is not None and seq != exp:
            ahead = (seq - exp) & 0xFFFFFFFF
            if ahead < 0x80000000:
                self.counts[f"lost:{name}"] += ahead
            else:
                self.counts[f"reordered:{name}"] += 1
                return
        self.expected[name] = (seq + 1) & 0xFFFFFFFF
        pub = self.publishers[name]
        pub.seq = seq  # the bus sequence follows the datagrams, so gaps stay visible
        pub.publish(batch.t0_ns, batch.dt_ns, batch.data)
        self.counts["published"] += 1

    def _stream_of(self, batch: wire.Batch) -> str:
        """The car's stream a batch from the unit belongs to, checked against its kind."""
        name = batch.stream
        if name not in self.publishers:
            raise wire.WireError(f"unknown stream {name!r} (known: "
                                 f"{', '.join(self.publishers)})")
        if batch.kind != wire.STREAM_KIND[name]:
            raise wire.WireError(f"stream {name}: a batch of kind {batch.kind.name}, the "
                                 f"stream carries {wire.STREAM_KIND[name].name}")
        return name

    def _drop(self, reason: str, sender, detail: str) -> None:
        self.counts[reason] += 1
        if self.counts[reason] == 1:
            log.warning("bridge: dropped a datagram (%s) from %s: %s (counting further "
                        "ones silently)", reason, sender, detail)

    def run(self, stop: threading.Event, on_subscribed=None) -> dict:
        """Receive and publish until ``stop``; ``on_subscribed()`` is called once, when
        every stream's key has a subscriber on the bus."""
        while not stop.is_set():
            if on_subscribed is not None and all(p.matched for p in self.publishers.values()):
                on_subscribed()
                on_subscribed = None
            try:
                # one byte more than the limit: a longer datagram shows as too long
                datagram, sender = self.sock.recvfrom(self.max_datagram_bytes + 1)
            except TimeoutError:
                continue
            except OSError:
                break
            self.handle(datagram, sender)
        return self.report()

    def report(self) -> dict:
        lost = {k.split(":", 1)[1]: v for k, v in self.counts.items() if k.startswith("lost:")}
        reordered = {k.split(":", 1)[1]: v for k, v in self.counts.items()
                     if k.startswith("reordered:")}
        return {"published": self.counts["published"], "lost": lost, "reordered": reordered,
                "malformed": self.counts["malformed"], "oversize": self.counts["oversize"]}

    def close(self) -> None:
        self.sock.close()
        self.token.undeclare()
        for pub in self.publishers.values():
            pub.undeclare()
