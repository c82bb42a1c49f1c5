"""The twin workers seen from the bus: who follows which car, and what a handover cost.

:class:`FleetWatch` listens to the workers' liveliness tokens and health
(``twin/@workers/<id>[/health]``), every car's twin health (``twin/<tower>/<car>/health``,
which names its worker) and output stream (``.../output/imu/cabin``). A car's
output comes from one publisher per twin it runs on; a batch from another publisher is
a handover (:func:`twin.bus.stream.seq_gap`), whose gap is counted in sensor time (the
samples no worker produced; negative when the new twin's outputs overlap the old one's)
and in wall time (since the last batch of the old worker).
A car's followers are the publishers of its output heard in the last
:data:`FOLLOWER_WINDOW_S`: two for a while after a handover, one in steady state.
"""

from __future__ import annotations

import json
import threading
import time
from dataclasses import dataclass, field

from twin.bus import wire
from twin.bus.keys import OUTPUT_PATH, TWIN_ROOT, WORKERS_ROOT
from twin.bus.stream import seq_gap, source_of

FOLLOWER_WINDOW_S = 0.5  # a publisher silent this long no longer counts as following


@dataclass
class CarView:
    """One car's outputs as they arrive."""

    worker: str | None = None  # the worker its newest health names
    health: dict | None = None  # that health, as the worker published it
    health_arrival_s: float = 0.0
    outputs: int = 0
    missing_batches: int = 0  # sequence gaps within one publisher
    last_source: bytes | None = None
    last_seq: int = 0
    last_end_ns: int = 0
    last_dt_ns: int = 0
    last_arrival_s: float = 0.0
    sources: dict = field(default_factory=dict)  # publisher id -> its last arrival
    handovers: list = field(default_factory=list)

    def followers(self, now_s: float) -> int:
        return sum(now_s - t < FOLLOWER_WINDOW_S for t in self.sources.values())


class FleetWatch:
    """Watches the workers and the cars' outputs on ``session`` (reads only)."""

    def __init__(self, session, cars: str = f"{TWIN_ROOT}/*/*", outputs: bool = True):
        """``outputs``: also follow the residual streams, for the handovers' gaps (a view
        that needs only who follows what and the health leaves them out)."""
        import zenoh
        self._delete = zenoh.SampleKind.DELETE
        self.cars: dict[str, CarView] = {}
        self.alive: set[str] = set()
        self.worker_health: dict[str, dict] = {}
        self.worker_events: list[dict] = []  # {t_s, worker, change: joined | left}
        self._lock = threading.Lock()
        cars = cars.rstrip("/")
        self._subs = [
            session.liveliness().declare_subscriber(f"{WORKERS_ROOT}/*", self._on_token,
                                                    history=True),
            session.declare_subscriber(f"{WORKERS_ROOT}/*/health", self._on_worker_health),
            session.declare_subscriber(f"{cars}/health", self._on_car_health),
        ]
        if outputs:
            self._subs.append(session.declare_subscriber(f"{cars}/{OUTPUT_PATH}",
                                                         self._on_output))

    def _on_token(self, sample) -> None:
        worker = str(sample.key_expr).rsplit("/", 1)[-1]
        left = sample.kind == self._delete
        with self._lock:
            (self.alive.discard if left else self.alive.add)(worker)
            self.worker_events.append({"t_s": time.time(), "worker": worker,
                                       "change": "left" if left else "joined"})

    def _on_worker_health(self, sample) -> None:
        try:
            health = json.loads(sample.payload.to_bytes())
            worker = str(health["worker"])
        except (ValueError, KeyError, TypeError):
            return  # not a worker's health: nothing to show
        with self._lock:
            self.worker_health[worker] = health

    def _on_car_health(self, sample) -> None:
        try:
            health = json.loads(sample.payload.to_bytes())
        except ValueError:
            return
        if not isinstance(health, dict):
            return
        worker = health.get("worker")
        car = str(sample.key_expr).removesuffix("/health")
        with self._lock:
            view = self.cars.setdefault(car, CarView())
            view.worker, view.health, view.health_arrival_s = worker, health, time.time()
            for handover in view.handovers:
                if handover["to_worker"] is None and worker != handover["from_worker"]:
                    handover["to_worker"] = worker

    def _on_output(self, sample) -> None:
        now = time.time()
        head = wire.peek(sample.payload.to_bytes())
        if head is None:
            return
        source = source_of(sample)
        car = str(sample.key_expr).removesuffix("/" + OUTPUT_PATH)
        with self._lock:
            view = self.cars.setdefault(car, CarView())
            if view.outputs:
                gap = seq_gap(view.last_seq, head.seq, view.last_source, source)
                if gap is None and source not in view.sources:
                    view.handovers.append({
                        "t_s": now, "from_worker": view.worker, "to_worker": None,
                        "gap_s": (head.t0_ns - view.last_end_ns - view.last_dt_ns) * 1e-9,
                        "wall_gap_s": now - view.last_arrival_s})
                elif gap:
                    view.missing_batches += gap
            view.sources[source] = now
            view.outputs += 1
            view.last_source, view.last_seq = source, head.seq
            view.last_end_ns = head.t0_ns + head.dt_ns * (head.n - 1)
            view.last_dt_ns, view.last_arrival_s = head.dt_ns, now

    def healths(self) -> dict[str, tuple[dict, float]]:
        """Per car (``twin/<tower>/<car>``): its newest health and that message's age (s)."""
        now = time.time()
        with self._lock:
            return {car: (dict(v.health), now - v.health_arrival_s)
                    for car, v in self.cars.items() if v.health is not None}

    def snapshot(self) -> dict:
        """Workers, cars and handovers as plain data (the ``twin fleet --json`` summary)."""
        now = time.time()
        with self._lock:
            cars = {car: {"worker": v.worker, "outputs": v.outputs,
                          "followers_now": v.followers(now),
                          "missing_batches": v.missing_batches,
                          "stale_s": now - v.last_arrival_s if v.outputs else None,
                          "handovers": [dict(h) for h in v.handovers]}
                    for car, v in sorted(self.cars.items())}
            workers = {w: {"alive": w in self.alive,
                           "cars": self.worker_health.get(w, {}).get("cars", [])}
                       for w in sorted(self.alive | set(self.worker_health))}
            events = list(self.worker_events)
        return {"workers": workers, "cars": cars, "worker_events": events,
                "handovers": sum(len(c["handovers"]) for c in cars.values())}

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
