"""``twin record``: write every message on chosen keys to an MCAP file.

What is recorded: every payload that :func:`twin.bus.wire.decode` reads as a valid
batch (finite values, the kind of the key's first batch), as one message per sample
(:mod:`twin.record.mcap_write`), in arrival order, including duplicates and batches
that go back in time (they are valid batches; a replay then shows the twin the same
faults the live run had); and every health object of the twin
(``twin/<tower>/<car>/health``, JSON). A payload that does not decode, or whose kind
differs from the first batch of its key, is not recorded: it is counted and logged once
per key and reason through :class:`twin.bus.stream.DropLog` and shows in the summary. A
sample matched by several ``--keys`` expressions is recorded once.

The zenoh callback only queues the sample with its arrival time (Unix clock, the base
of the recording's times); one writer thread decodes and writes, and closes a chunk at
least every :data:`twin.record.mcap_write.FLUSH_INTERVAL_S`, so a killed recorder loses
at most about that much data.
"""

from __future__ import annotations

import logging
import queue
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from twin.bus import wire
from twin.bus.cli_common import set_on_signals
from twin.bus.stream import DropLog, seq_gap, source_of
from twin.errors import InputError
from twin.record import health, mcap_io

log = logging.getLogger("twin.record")


@dataclass
class RecordSummary:
    """What a recording run wrote."""

    file: str
    keys: list[str]
    duration_s: float
    messages: dict[str, int]
    dropped: dict[str, dict[str, int]]
    size_bytes: int
    stopped_by: str
    extra: dict = field(default_factory=dict)

    def as_dict(self) -> dict:
        return {"file": self.file, "keys": self.keys, "duration_s": self.duration_s,
                "messages": self.messages, "total_messages": sum(self.messages.values()),
                "dropped": self.dropped, "size_bytes": self.size_bytes,
                "stopped_by": self.stopped_by}


class Recorder:
    """Subscribes to key expressions and writes what arrives to a :class:`RecordingWriter`.

    Parameters
    ----------
    session : an open zenoh session.
    keys : key expressions to record.
    writer : the MCAP writer (closed by :meth:`stop`).
    """

    def __init__(self, session, keys: list[str], writer: mcap_io.RecordingWriter):
        import zenoh
        self.writer = writer
        self.drops = DropLog()
        self._last_seq: dict[str, tuple[int, bytes | None]] = {}  # seq, source id
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._exprs = [zenoh.KeyExpr(k) for k in keys]
        self._subs = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="twin-record-writer",
                                        daemon=True)
        self._thread.start()
        for i, expr in enumerate(self._exprs):
            self._subs.append(session.declare_subscriber(expr, self._callback_for(i)))

    def _callback_for(self, i: int):
        earlier = self._exprs[:i]

        def on_sample(sample) -> None:
            key = str(sample.key_expr)
            # Overlapping expressions deliver a sample to each subscriber: keep the first.
            if earlier and any(e.intersects(sample.key_expr) for e in earlier):
                return
            self._queue.put((key, sample.payload.to_bytes(), source_of(sample),
                             time.time_ns()))
        return on_sample

    def _run(self) -> None:
        interval = self.writer.flush_interval_s / 2
        while True:
            try:
                item = self._queue.get(timeout=interval)
            except queue.Empty:
                if self._stop.is_set():
                    return
                self.writer.tick()
                continue
            if item is None:
                return
            self._write(*item)

    def _write(self, key: str, payload: bytes, source: bytes | None = None,
               received_ns: int | None = None) -> None:
        if health.is_health_key(key):
            try:
                doc = health.parse(payload)
            except ValueError as exc:
                self.drops.add(key, "not recorded: not a health object", str(exc))
                return
            self.writer.add_json(key, doc, received_ns)
            return
        try:
            batch = wire.decode(payload, self.writer.kind_of(key))
        except wire.WireError as exc:
            self.drops.add(key, "not recorded: " + _reason(str(exc)), str(exc))
            return
        self._count_missing(key, batch.seq, source)
        self.writer.add(key, batch, received_ns)

    def _count_missing(self, key: str, seq: int, source: bytes | None = None) -> None:
        """Batches lost before they reached the recorder: a gap in the sequence numbers
        (a publisher that started again, :func:`twin.bus.stream.seq_gap`, is no loss)."""
        last = self._last_seq.get(key)
        self._last_seq[key] = (seq, source)
        gap = seq_gap(last[0], seq, last[1], source) if last is not None else None
        if gap:
            self.drops.add(key, "missing before recording (sequence gap)",
                           f"{gap} batch(es) before seq {seq}", n=gap)

    def stop(self) -> None:
        """Undeclare the subscribers, write what is queued and finish the file."""
        for sub in self._subs:
            sub.undeclare()
        self._queue.put(None)
        self._thread.join()
        self.writer.close()


def _reason(msg: str) -> str:
    for word in ("truncated", "oversized", "schema version", "CRC", "non-finite",
                 "bad magic", "unknown stream kind", "expected", "channels"):
        if word in msg:
            return "kind changed" if word == "expected" else word
    return "invalid"


def record(out: str | Path, keys: list[str], cfg, duration_s: float | None = None,
           ready=None, stop_event: threading.Event | None = None) -> RecordSummary:
    """Record until ``duration_s`` has passed or ``stop_event`` is set.

    ``ready`` (a callable) is called with the :class:`Recorder` once the subscribers are
    declared.
    """
    from twin.bus.session import open_session
    if not keys:
        raise InputError("record: give at least one key expression (--keys)")
    for k in keys:
        _check_keyexpr(k)
    if duration_s is not None and not duration_s > 0:
        raise InputError(f"--duration {duration_s}: must be > 0 s")
    writer = mcap_io.RecordingWriter(out, info={"recorder": "twin record",
                                                "keys": " ".join(keys)})
    stop_event = stop_event or threading.Event()
    session = open_session(cfg, is_hub=False)
    t_start = time.monotonic()
    stopped_by = "signal"
    rec = None
    try:
        rec = Recorder(session, keys, writer)
        if ready:
            ready(rec)
        if not stop_event.wait(duration_s):
            stopped_by = "duration"
        rec.stop()
    finally:
        if rec is not None and not writer.closed:
            rec.stop()
        session.close()
        writer.close()
    return RecordSummary(str(out), list(keys), round(time.monotonic() - t_start, 3),
                         dict(writer.counts), rec.drops.as_dict() if rec else {},
                         Path(out).stat().st_size, stopped_by)


def _check_keyexpr(k: str) -> None:
    import zenoh
    try:
        zenoh.KeyExpr(k)
    except Exception as exc:
        raise InputError(f"--keys {k!r}: not a valid key expression ({exc})") from None


def run_cli(args) -> int:
    """``twin record``: exit status 0, or 1 when it received nothing (twin.record.cli)."""
    from twin.bus.session import load_bus_config
    from twin.progress import nothing_received, watch_bus
    cfg = load_bus_config(args.bus).with_hub(args.hub)
    stop = threading.Event()
    set_on_signals(stop)  # so the file is finished, not torn
    logging.basicConfig(level=logging.WARNING, format="twin record: %(message)s")

    def ready(rec):
        print(f"twin record: recording {' '.join(args.keys)} to {args.out} "
              f"(hub {cfg.hub})", file=sys.stderr, flush=True)
        watch_bus("twin record", " ".join(args.keys), cfg,
                  lambda: bool(rec.writer.counts or rec.drops.counts), stop)

    summary = record(args.out, args.keys, cfg, args.duration, ready, stop)
    stop.set()  # ends the watch of a short run
    status = 0 if sum(summary.messages.values()) or summary.dropped else \
        nothing_received("twin record", " ".join(args.keys), cfg)
    if args.json:
        from twin.cli import print_json
        print_json(summary.as_dict())
        return status
    print(f"{summary.file}: {sum(summary.messages.values())} messages in "
          f"{summary.duration_s:.1f} s ({summary.size_bytes} bytes, stopped by "
          f"{summary.stopped_by})")
    for key, n in sorted(summary.messages.items()):
        print(f"  {key}: {n}")
    for key, reasons in sorted(summary.dropped.items()):
        for reason, n in sorted(reasons.items()):
            print(f"  {key}: {n} {reason}")
    return status
