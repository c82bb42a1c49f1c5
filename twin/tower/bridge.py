"""``twin bridge``: the tower-side process between the data-acquisition unit and zenoh.

It receives sensor frames as UDP datagrams on loopback (:mod:`twin.tower.udp`) and
publishes each as a batch on the car's keys. Lost datagrams (a jump in a stream's
sequence numbers) and reordered ones (a number already passed: dropped, since the twin
would refuse time going backwards) are counted per stream and reported.
"""

from __future__ import annotations

import logging
import socket
import threading
from collections import Counter

from twin.bus import wire
from twin.bus.keys import CarKeys
from twin.bus.stream import BatchPublisher
from twin.tower import udp
from twin.tower.emulator import stream_keys, stream_kind

log = logging.getLogger("twin.bridge")


class Bridge:
    def __init__(self, session, keys: CarKeys, bind=("127.0.0.1", 0)):
        self.keys = keys
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 << 20)
        self.sock.bind(bind)
        self.sock.settimeout(0.2)
        self.publishers = {name: BatchPublisher(session, key, stream_kind(name))
                           for name, key in stream_keys(keys).items()}
        self.expected: dict[str, int] = {}
        self.counts = Counter()

    @property
    def address(self):
        return self.sock.getsockname()

    def handle(self, datagram: bytes) -> None:
        try:
            name, seq, t0, dt, data = udp.unpack_frame(datagram)
        except udp.FrameError as exc:
            self.counts["malformed"] += 1
            if self.counts["malformed"] == 1:
                log.warning("bridge: dropped a bad frame: %s", exc)
            return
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
        pub.seq = seq  # the bus sequence follows the sensor frames, so gaps stay visible
        try:
            pub.publish(t0, dt, data)
        except wire.WireError as exc:
            self.counts["malformed"] += 1
            log.warning("bridge: frame of %s not publishable: %s", name, exc)
            return
        self.counts["published"] += 1

    def run(self, stop: threading.Event) -> dict:
        while not stop.is_set():
            try:
                datagram, _ = self.sock.recvfrom(udp.MAX_DATAGRAM)
            except TimeoutError:
                continue
            except OSError:
                break
            self.handle(datagram)
        return self.report()

    def report(self) -> dict:
        lost = {k.split(":", 1)[1]: v for k, v in self.counts.items() if k.startswith("lost:")}
        reordered = {k.split(":", 1)[1]: v for k, v in self.counts.items()
                     if k.startswith("reordered:")}
        return {"published": self.counts["published"], "lost": lost, "reordered": reordered,
                "malformed": self.counts["malformed"]}

    def close(self) -> None:
        self.sock.close()
        for pub in self.publishers.values():
            pub.undeclare()
