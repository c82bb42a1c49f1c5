"""``twin replay``: publish a recording on its keys with the original relative timing.

Timing basis: the MCAP **publish time** (v2: when the recorder received the batch, on
its Unix clock; v1: the publisher's clock from the batch header). It is one wall clock
for every stream, so the streams keep their relative phase even when each sensor has
its own clock, and the bridge's batching jitter is reproduced. If any selected message
has no publish time (0), its ``log_time`` is used instead.
Messages go out in file (arrival) order; message i is due at
``start + (t_i - t_first) / speed`` on :func:`time.perf_counter`, computed from the
start, so lateness never accumulates (a late message goes out at once, the next is
still due at its own time).

Each batch goes out as the bus carries batches now (:func:`twin.bus.wire.encode`,
whatever the recording's format): the first pass the recorded samples, times and
sequence numbers unchanged. Only looping rewrites: pass p adds ``p * span`` to each
batch's sensor time t0 (``span`` = the recording's sensor-time extent plus one sample
interval, one value for all keys, so streams stay aligned) and ``p * n_key`` to its
sequence number (so sequences continue without a gap). Without that, a twin drops the
second pass as "time backwards". A health object goes out as the JSON it was.

By default only the tower side (``multi/**``) is replayed: the twin's own output
(``twin/**``) is what a replayed twin should produce again.
"""

from __future__ import annotations

import dataclasses
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.bus import wire
from twin.bus.cli_common import set_on_signals
from twin.bus.keys import parse_sensor_key
from twin.bus.stream import EXPRESS, announce_car
from twin.errors import InputError
from twin.record import mcap_io

DEFAULT_KEYS = ("multi/**",)


def shift_batch(batch: wire.Batch, dt0_ns: int, dseq: int) -> bytes:
    """The payload of a batch with t0 moved by ``dt0_ns`` and seq by ``dseq``."""
    return wire.encode(dataclasses.replace(batch, t0_ns=batch.t0_ns + dt0_ns,
                                           seq=(batch.seq + dseq) & 0xFFFFFFFF))


@dataclass
class ReplayPlan:
    """The selected messages and their schedule (seconds from the start, at speed 1)."""

    messages: list[mcap_io.Message]
    payloads: list[bytes]  # of the first pass
    due_s: np.ndarray
    basis: str
    period_s: float
    loop_t0_shift_ns: int
    seq_shift: dict[str, int]


def plan(rec: mcap_io.Recording, keys: list[str]) -> ReplayPlan:
    import zenoh
    exprs = [zenoh.KeyExpr(k) for k in keys]
    chosen = {c.key for c in rec.channels.values()
              if any(e.intersects(zenoh.KeyExpr(c.key)) for e in exprs)}
    msgs = [m for m in rec.messages if m.key in chosen]
    if not msgs:
        raise InputError(f"{rec.path}: no messages on {' '.join(keys)} "
                         f"(keys: {', '.join(sorted(rec.counts())) or 'none'})")
    use_pub = all(m.publish_time_ns for m in msgs)
    basis = "publish_time" if use_pub else "log_time"
    t = np.array([m.publish_time_ns if use_pub else m.log_time_ns for m in msgs],
                 dtype=np.int64)
    due_s = (t - t.min()) * 1e-9
    starts, ends, dts, per_key, payloads = [], [], [], {}, []
    for m in msgs:
        try:
            b = m.batch
        except wire.WireError as exc:
            raise InputError(f"{rec.path}: {m.key}: {exc}") from None
        if b is not None:
            starts.append(b.t0_ns)
            ends.append(b.t_end_ns)
            dts.append(b.dt_ns)
        payloads.append(m.data if b is None else wire.encode(b))
        per_key[m.key] = per_key.get(m.key, 0) + 1
    shift = int(max(ends) - min(starts) + max(dts)) if starts else 0
    # One pass lasts the recording's span plus a typical gap between messages.
    steps = np.diff(np.sort(due_s))
    gap = float(np.median(steps[steps > 0])) if (steps > 0).any() else 0.01
    period = float(due_s.max()) + gap
    return ReplayPlan(msgs, payloads, due_s, basis, period, shift, per_key)


@dataclass
class ReplaySummary:
    file: str
    keys: list[str]
    basis: str
    speed: float
    passes: int
    published: dict[str, int]
    duration_s: float
    recorded_span_s: float
    late_p50_ms: float
    late_p99_ms: float
    recovered: bool
    stopped_by: str

    def as_dict(self) -> dict:
        return {"file": self.file, "keys": self.keys, "timing_basis": self.basis,
                "speed": self.speed, "passes": self.passes, "published": self.published,
                "total_published": sum(self.published.values()),
                "duration_s": self.duration_s, "recorded_span_s": self.recorded_span_s,
                "late_p50_ms": self.late_p50_ms, "late_p99_ms": self.late_p99_ms,
                "recovered": self.recovered, "stopped_by": self.stopped_by}


def replay(path: str | Path, cfg, speed: float = 1.0, passes: int | None = 1,
           keys: list[str] | None = None, is_hub: bool = True, wait_s: float = 5.0,
           stop_event: threading.Event | None = None, log=None) -> ReplaySummary:
    """Publish a recording; ``passes=None`` loops until ``stop_event`` is set.

    Before the first message it waits up to ``wait_s`` for every key to have a
    subscriber, so that a twin started just before does not miss the beginning.
    """
    import zenoh

    from twin.bus.session import open_session
    if not speed > 0:
        raise InputError(f"--speed {speed}: must be > 0")
    if passes is not None and passes < 1:
        raise InputError(f"--passes {passes}: must be >= 1")
    rec = mcap_io.read_recording(path)
    if rec.recovered and log:
        log(f"{path}: unfinished file, replaying the {len(rec.messages)} recovered "
            f"messages ({rec.lost_bytes} bytes lost at the end)")
    keys = list(keys or DEFAULT_KEYS)
    p = plan(rec, keys)
    stop_event = stop_event or threading.Event()
    session = open_session(cfg, is_hub=is_hub)
    pubs = {}
    tokens = []  # one per car, as a tower announces it
    published: dict[str, int] = {}
    late: list[float] = []
    done = 0
    t_start = time.perf_counter()
    try:
        batch_keys = {m.key for m in p.messages if m.batch is not None}
        for key in p.seq_shift:
            enc = wire.batch_encoding() if key in batch_keys else \
                zenoh.Encoding.APPLICATION_JSON
            pubs[key] = session.declare_publisher(
                key, encoding=enc, congestion_control=zenoh.CongestionControl.BLOCK,
                express=EXPRESS)
        cars = {parsed[0].base for key in p.seq_shift
                if (parsed := parse_sensor_key(key)) is not None}
        tokens = [announce_car(session, base) for base in sorted(cars)]
        if log:
            log(f"{len(pubs)} keys declared; waiting up to {wait_s:g} s for their "
                "subscribers")
        deadline = time.monotonic() + wait_s
        while time.monotonic() < deadline and not stop_event.is_set() and \
                not all(pub.matching_status.matching for pub in pubs.values()):
            time.sleep(0.02)
        t_start = time.perf_counter()
        while passes is None or done < passes:
            base_s = done * p.period_s / speed
            for m, payload, due in zip(p.messages, p.payloads, p.due_s, strict=True):
                target = t_start + base_s + due / speed
                now = time.perf_counter()
                if target > now and stop_event.wait(target - now):
                    break
                if stop_event.is_set():
                    break
                data = payload if done == 0 or m.batch is None else shift_batch(
                    m.batch, done * p.loop_t0_shift_ns, done * p.seq_shift[m.key])
                pubs[m.key].put(data)
                late.append(time.perf_counter() - target)
                published[m.key] = published.get(m.key, 0) + 1
            if stop_event.is_set():
                break
            done += 1
        # Express puts are on the wire already; a short linger lets the last ones land.
        time.sleep(0.2)
    finally:
        for entity in (*tokens, *pubs.values()):
            entity.undeclare()
        session.close()
    lat = np.array(late) * 1e3 if late else np.zeros(1)
    return ReplaySummary(str(path), keys, p.basis, speed, done, published,
                         round(time.perf_counter() - t_start, 3),
                         round(float(p.due_s.max()), 3),
                         round(float(np.percentile(lat, 50)), 3),
                         round(float(np.percentile(lat, 99)), 3), rec.recovered,
                         "signal" if stop_event.is_set() else "end")


def run_cli(args) -> int:
    from twin.bus.session import load_bus_config
    cfg = load_bus_config(args.bus).with_hub(args.hub)
    stop = threading.Event()

    set_on_signals(stop)
    passes = args.passes if args.passes is not None else (None if args.loop else 1)
    summary = replay(args.file, cfg, args.speed, passes, args.keys, not args.join,
                     args.wait, stop, log=lambda s: print(f"twin replay: {s}",
                                                          file=sys.stderr, flush=True))
    if args.json:
        from twin.cli import print_json
        print_json(summary.as_dict())
        return 0
    total = sum(summary.published.values())
    print(f"{summary.file}: {total} messages in {summary.passes} pass(es) at "
          f"x{summary.speed:g}, {summary.duration_s:.2f} s (recorded span "
          f"{summary.recorded_span_s:.2f} s, timing by {summary.basis}, late p50 "
          f"{summary.late_p50_ms:.3f} ms, p99 {summary.late_p99_ms:.3f} ms)")
    for key, n in sorted(summary.published.items()):
        print(f"  {key}: {n}")
    return 0
