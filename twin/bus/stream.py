"""Publishing and receiving sample batches, with every bad message counted.

A :class:`StreamGuard` checks each received batch of one key: it must decode (right
size, schema version, CRC, finite values), must not repeat the previous batch, and
must not go back in sensor time. A bad batch is dropped, counted by reason, and logged
once per key and reason; a gap in the sequence numbers is counted and passed on, so the
consumer can bridge it. Sequence numbers are 32 bits and wrap; a jump back (a gap of
2**31 or more in unsigned arithmetic, :func:`seq_gap`) is a publisher that started again
from 0, counted as ``restarted``, not as four billion missing batches.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import Counter
from dataclasses import dataclass, field

from twin.bus import wire

log = logging.getLogger("twin.bus")

SEQ_MODULUS = 1 << 32  # batch sequence numbers are uint32 (twin.bus.wire) and wrap
SEQ_RESTART = 1 << 31  # an unsigned gap this large is a jump back


def seq_gap(last: int, seq: int) -> int | None:
    """Batches missing between sequence numbers ``last`` and ``seq`` (0: ``seq`` is the
    next one, across a wrap too), or None when ``seq`` jumps back: the publisher started
    again (a gap of 2**31 or more in unsigned arithmetic)."""
    gap = (seq - last - 1) % SEQ_MODULUS
    return None if gap >= SEQ_RESTART else gap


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
        self.last_seq: int | None = None
        self.last_end_ns: int | None = None
        self.accepted = 0
        self.missing_batches = 0
        self.restarts = 0  # the publisher started again (its sequence jumped back)

    def check(self, payload: bytes) -> wire.Batch | None:
        try:
            batch = wire.decode(payload, self.kind)
        except wire.WireError as exc:
            self.drops.add(self.key, f"malformed ({_reason_class(str(exc))})", str(exc))
            return None
        if self.last_seq is not None:
            if batch.seq == self.last_seq:
                self.drops.add(self.key, "duplicate", f"seq {batch.seq} again")
                return None
            if batch.t0_ns <= self.last_end_ns:
                self.drops.add(self.key, "time backwards",
                               f"batch starts at {batch.t0_ns} ns, previous ended at "
                               f"{self.last_end_ns} ns (seq {batch.seq})")
                return None
            gap = seq_gap(self.last_seq, batch.seq)
            if gap is None:
                self.restarts += 1
                self.drops.add(self.key, "restarted", f"seq {batch.seq} after "
                               f"{self.last_seq}: the publisher started again")
            elif gap:
                self.missing_batches += gap
                self.drops.add(self.key, "gap", f"{gap} batch(es) missing before seq "
                               f"{batch.seq}", n=gap)
        self.last_seq = batch.seq
        self.last_end_ns = batch.t_end_ns
        self.accepted += 1
        return batch


def _reason_class(msg: str) -> str:
    for word in ("truncated", "oversized", "schema version", "CRC", "non-finite",
                 "bad magic", "unknown stream kind", "channels"):
        if word in msg:
            return word
    return "invalid"


class BatchPublisher:
    """Publishes batches of one kind on one key with running sequence numbers."""

    def __init__(self, session, key: str, kind: wire.Kind, block: bool = True):
        import zenoh
        self.key = key
        self.kind = kind
        self.seq = 0
        cc = zenoh.CongestionControl.BLOCK if block else zenoh.CongestionControl.DROP
        self.pub = session.declare_publisher(key, encoding=wire.encoding_for(kind),
                                             congestion_control=cc, express=True)

    def publish(self, t0_ns: int, dt_ns: int, data) -> bytes:
        payload = wire.encode(wire.Batch(self.kind, self.seq, t0_ns, dt_ns, data,
                                         time.time_ns()))
        self.pub.put(payload)
        self.seq = (self.seq + 1) % SEQ_MODULUS
        return payload

    def undeclare(self) -> None:
        self.pub.undeclare()
