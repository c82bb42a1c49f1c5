"""Publishing and receiving sample batches, with every bad message counted.

A :class:`StreamGuard` checks each received batch of one key: it must decode (a
``multi_twin.v2.SampleBatch`` or a version-1 batch, :mod:`twin.bus.wire`; right size,
kind, CRC, finite values), must not repeat the previous batch, and
must not go back in sensor time. A bad batch is dropped, counted by reason, and logged
once per key and reason; a gap in the sequence numbers is counted and passed on, so the
consumer can bridge it. Sequence numbers are 32 bits and wrap.

A publisher that started again (a restarted emulator, bridge or live twin) is counted
as ``restarted``, never as missing batches: every :class:`BatchPublisher` sends a random
source id of its own as the zenoh attachment of each batch (:func:`source_of` reads it),
so a batch from another source than the last one is a restart, whatever its sequence
number. A subscriber that finds a restarted publisher only seconds later sees its
sequence past the dead one's last number (it went on publishing meanwhile): by the
numbers alone a gap, and the new publisher's clock, started again too, reads as a
continuation. Without ids (``twin replay``, which republishes recorded batches as they
were, restarts of the recorded publisher included, and publishers of other code), a jump
back (a gap of 2**31 or more in unsigned arithmetic) is a restart, not four billion
missing batches. Both are one rule, :func:`seq_gap`.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from collections import Counter
from dataclasses import dataclass, field

from twin.bus import wire

log = logging.getLogger("twin.bus")

SEQ_MODULUS = 1 << 32  # batch sequence numbers are uint32 (twin.bus.wire) and wrap
SEQ_RESTART = 1 << 31  # an unsigned gap this large is a jump back
SOURCE_ID_BYTES = 8  # the random id of a BatchPublisher, sent as each batch's attachment
# Batches go through zenoh's own batching, not one network write each (express): on
# loopback a subscriber's CPU time per 0.5 kB batch falls from 45 to 11 us, and a
# router's from 23 to 1.4 us (``twin bench fleet``), for about 0.1 ms more median latency
# and the same p99 at 1 kHz. Per car that is the difference between the bus and the twin
# setting the cost (issue 16).
EXPRESS = False


def seq_gap(last: int, seq: int, last_source: bytes | None = None,
            source: bytes | None = None) -> int | None:
    """Batches missing between sequence numbers ``last`` and ``seq`` (0: ``seq`` is the
    next one, across a wrap too), or None when ``seq`` comes from a publisher that
    started again: another source id than the last batch's (``last_source``, ``source``:
    :func:`source_of`; a batch without one has None), or, without ids, a jump back (a
    gap of 2**31 or more in unsigned arithmetic). A jump back from the same id is a late
    or repeated batch of that publisher: 0, nothing missing (the guard drops it as time
    going backwards)."""
    if source != last_source:
        return None
    gap = (seq - last - 1) % SEQ_MODULUS
    if gap >= SEQ_RESTART:
        return None if source is None else 0
    return gap


def source_of(sample) -> bytes | None:
    """The source id a :class:`BatchPublisher` attached to a zenoh sample (None: the
    sample has no attachment, or one that is not a source id)."""
    att = sample.attachment
    if att is None:
        return None
    raw = att.to_bytes()
    return raw if len(raw) == SOURCE_ID_BYTES else None


def new_source_id() -> bytes:
    """A random source id: a publisher started again gets another."""
    return os.urandom(SOURCE_ID_BYTES)


@dataclass
class DropLog:
    """Counts of dropped or flagged messages by (key, reason); logs each pair once."""

    counts: Counter = field(default_factory=Counter)
    _lock: threading.Lock = field(default_factory=threading.Lock)

    def add(self, key: str, reason: str, detail: str = "", n: int = 1) -> None:
        with self._lock:
            first = (key, reason) not in self.counts
            self.counts[(key, reason)] += n
        if first:
            log.warning("%s: %s%s (counting further ones silently)", key, reason,
                        f": {detail}" if detail else "")

    def total(self, reason: str | None = None) -> int:
        with self._lock:
            return sum(v for (k, r), v in self.counts.items() if reason in (None, r))

    def as_dict(self) -> dict[str, dict[str, int]]:
        out: dict[str, dict[str, int]] = {}
        with self._lock:
            for (k, r), v in self.counts.items():
                out.setdefault(k, {})[r] = v
        return out


class StreamGuard:
    """Checks the batches of one key in arrival order."""

    def __init__(self, key: str, drops: DropLog, kind: wire.Kind | None = None):
        self.key = key
        self.kind = kind
        self.drops = drops
        self._start_afresh()

    def _start_afresh(self) -> None:
        self.last_seq: int | None = None
        self.last_source: bytes | None = None
        self.last_end_ns: int | None = None
        self.accepted = 0
        self.missing_batches = 0
        self.last_gap = 0  # batches missing just before the last one taken
        self.restarts = 0  # the publisher started again (its sequence jumped back)

    def restarted(self, seq: int, source: bytes | None = None) -> bool:
        """Whether batch ``seq`` from ``source`` comes from a publisher that started again
        since the last batch this guard took (:func:`seq_gap`); the same number from the
        same source is a duplicate, for :meth:`accept`."""
        if self.last_seq is None or (seq == self.last_seq and source == self.last_source):
            return False
        return seq_gap(self.last_seq, seq, self.last_source, source) is None

    def receive(self, payload: bytes, source: bytes | None = None
                ) -> tuple[wire.Batch | None, bool]:
        """The batch (None when it is dropped) and whether its publisher started again
        (:meth:`restarted`), for a consumer that follows restarts: the guard then starts
        afresh on that batch, as a new guard would, so the new stream's clock is not
        refused as time going backwards. :meth:`check` refuses such a batch instead."""
        batch = self.decode(payload)
        if batch is None:
            return None, False
        restarted = self.restarted(batch.seq, source)
        if restarted:
            self._start_afresh()
        return self.accept(batch, source), restarted

    def check(self, payload: bytes, source: bytes | None = None) -> wire.Batch | None:
        """The batch, or None when it is dropped; ``source``: its publisher's id
        (:func:`source_of`). :meth:`decode`, then :meth:`accept`."""
        batch = self.decode(payload)
        return None if batch is None else self.accept(batch, source)

    def decode(self, payload: bytes) -> wire.Batch | None:
        """The batch, or None when it is malformed (counted by reason)."""
        try:
            return wire.decode(payload, self.kind)
        except wire.WireError as exc:
            self.drops.add(self.key, f"malformed ({_reason_class(str(exc))})", str(exc))
            return None

    def accept(self, batch: wire.Batch, source: bytes | None = None) -> wire.Batch | None:
        """The decoded ``batch`` in arrival order: None when it is dropped (a duplicate,
        time going backwards); gaps and restarts are counted."""
        if self.last_seq is not None:
            if batch.seq == self.last_seq and source == self.last_source:
                self.drops.add(self.key, "duplicate", f"seq {batch.seq} again")
                return None
            # a restarted publisher whose clock started again is dropped here too: a
            # consumer that follows restarts takes batches with :meth:`receive`
            if batch.t0_ns <= self.last_end_ns:
                self.drops.add(self.key, "time backwards",
                               f"batch starts at {batch.t0_ns} ns, previous ended at "
                               f"{self.last_end_ns} ns (seq {batch.seq})")
                return None
            gap = seq_gap(self.last_seq, batch.seq, self.last_source, source)
            self.last_gap = gap or 0
            if gap is None:
                self.restarts += 1
                self.drops.add(self.key, "restarted", f"seq {batch.seq} after "
                               f"{self.last_seq}: the publisher started again")
            elif gap:
                self.missing_batches += gap
                self.drops.add(self.key, "gap", f"{gap} batch(es) missing before seq "
                               f"{batch.seq}", n=gap)
        self.last_seq = batch.seq
        self.last_source = source
        self.last_end_ns = batch.t_end_ns
        self.accepted += 1
        return batch


def _reason_class(msg: str) -> str:
    for word in ("truncated", "oversized", "schema version", "CRC", "non-finite",
                 "bad magic", "unknown stream kind", "channels"):
        if word in msg:
            return word
    return "not a batch" if f"not a {wire.SCHEMA}" in msg else "invalid"


def announce_car(session, base: str):
    """A liveliness token on the car's key base (``multi/<tower>/<car>``) for as long as
    its sensor streams are published: how twin workers learn of the car
    (:mod:`twin.live.worker`). Undeclare it with the publishers."""
    return session.liveliness().declare_token(base)


class BatchPublisher:
    """Publishes batches of one kind on one key with running sequence numbers from 0,
    each with this publisher's random source id as its attachment (:func:`seq_gap`)."""

    def __init__(self, session, key: str, kind: wire.Kind, block: bool = True):
        import zenoh
        self.key = key
        self.kind = kind
        self.seq = 0
        self.source = new_source_id()
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self.pub = session.declare_publisher(key, encoding=wire.batch_encoding(),
                                             congestion_control=cc, express=EXPRESS)

    def publish(self, t0_ns: int, dt_ns: int, data) -> bytes:
        payload = wire.encode(wire.Batch(self.kind, self.seq, t0_ns, dt_ns, data,
                                         time.time_ns()))
        self.pub.put(payload, attachment=self.source)
        self.seq = (self.seq + 1) % SEQ_MODULUS
        return payload

    @property
    def matched(self) -> bool:
        """Whether a subscriber on the bus matches the key."""
        return self.pub.matching_status.matching

    def undeclare(self) -> None:
        self.pub.undeclare()
