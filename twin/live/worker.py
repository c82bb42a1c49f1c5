"""``twin live --worker``: one of several twin processes that share the cars.

Each worker holds a zenoh liveliness token ``twin/@workers/<id>`` and watches the
others'. It learns of the cars from the tokens their publishers hold on each car's key
base (``multi/<tower>/<car>``: the emulator, the bridge and the replayer declare one,
:func:`twin.bus.stream.announce_car`), and follows those that the rendezvous rule
(:mod:`twin.live.sharding`) gives it over the live set: it subscribes to those cars'
streams only, so a car's sensor data reach one worker, and steps them in its own
:class:`~twin.live.runner.LiveTwin`, which publishes on ``twin/<tower>/<car>/`` with the
worker's id in each car's health.

When a token goes, the others take that worker's cars: a worker that stops undeclares
it; one killed loses it when the router sees its TCP link close (at once on a live
machine) or, when its machine is gone, after the zenoh lease (10 s by default). When a
token appears, each worker gives the newcomer its share. There is no coordinator: every
worker applies the same rule to the same two sets, so a car has one worker once the
liveliness news has reached them all (milliseconds on one router).

Each worker publishes its own health on ``twin/@workers/<id>/health`` (JSON, every
health period): its cars, the workers it sees, and the cars it took and gave.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import re
import socket
import threading
import time

from twin.bus.keys import WORKERS_ROOT, parse_car_base, worker_health, worker_token
from twin.live.params_bus import ParamsFollower
from twin.live.runner import LiveTwin
from twin.live.sharding import owner_of

log = logging.getLogger("twin.live.worker")

MEMBERS_QUERY_TIMEOUT_S = 2.0  # the first look at the live workers, before claiming cars


def default_worker_id() -> str:
    """``<host>-<pid>``: unique on a fleet and readable in a log."""
    host = re.sub(r"[^A-Za-z0-9_\-]", "-", socket.gethostname()) or "host"
    return f"{host}-{os.getpid()}"


class Worker:
    """A twin worker on ``session``: follows its share of the cars matched by
    ``selector`` (``multi/<tower>/<car>`` with wildcards). ``live`` goes to
    :class:`~twin.live.runner.LiveTwin`."""

    def __init__(self, session, selector: str = "multi/*/*", params=None,
                 worker_id: str | None = None, health_period_s: float = 1.0,
                 params_from_bus: bool = True, **live):
        self.id = worker_id or default_worker_id()
        worker_token(self.id)  # an id the key space cannot hold is refused here
        self.session = session
        self.selector = selector.rstrip("/")
        self.health_period_s = health_period_s
        self.owned: frozenset[str] = frozenset()
        self.events: list[dict] = []  # cars taken and given: {t_s, car, change, workers}
        self._members: set[str] = {self.id}
        self._cars: set[str] = set()
        self._lock = threading.Lock()
        self._changed = threading.Event()
        self._stop = threading.Event()
        self.twin = LiveTwin(session, selector, params, follows=self._follows,
                             worker_id=self.id, health_period_s=health_period_s, **live)
        # the server's set in force, if one announces it, before the first car is built
        self.params = ParamsFollower(session, self.twin.set_params, self.twin.drops) \
            if params_from_bus else None
        liveliness = session.liveliness()
        self._member_sub = liveliness.declare_subscriber(
            f"{WORKERS_ROOT}/*", self._on_member, history=True)
        # the live set before this worker claims anything: otherwise it would follow
        # every car for the moment the subscriber's history takes to arrive
        for reply in liveliness.get(f"{WORKERS_ROOT}/*", timeout=MEMBERS_QUERY_TIMEOUT_S):
            with contextlib.suppress(Exception):  # an error reply names no worker
                self._add_member(str(reply.ok.key_expr).rsplit("/", 1)[-1])
        # the cars: a token each, not a data stream, so that learning of a car costs
        # the router nothing per batch however many workers there are
        self._discovery = liveliness.declare_subscriber(self.selector, self._on_car,
                                                        history=True)
        self._token = liveliness.declare_token(worker_token(self.id))
        self._health_pub = session.declare_publisher(worker_health(self.id))
        self._thread = threading.Thread(target=self._run, name="twin-worker", daemon=True)
        self._thread.start()

    # ---- zenoh callbacks: note the news, the worker's thread acts on it ----------------
    def _on_member(self, sample) -> None:
        import zenoh
        worker = str(sample.key_expr).rsplit("/", 1)[-1]
        if sample.kind != zenoh.SampleKind.DELETE:
            self._add_member(worker)
        elif worker != self.id:
            with self._lock:
                known = worker in self._members
                self._members.discard(worker)
            if known:
                log.info("worker %s: %s left", self.id, worker)
                self._changed.set()

    def _add_member(self, worker: str) -> None:
        with self._lock:
            new = worker not in self._members
            self._members.add(worker)
        if new:
            log.info("worker %s: %s joined", self.id, worker)
            self._changed.set()

    def _on_car(self, sample) -> None:
        """A car's token appeared (a car once seen stays known: a tower that restarts
        declares its token again, and the car's twin restarts on its new streams)."""
        import zenoh
        base = str(sample.key_expr)
        if base in self._cars or sample.kind == zenoh.SampleKind.DELETE:
            return
        if parse_car_base(base) is None:
            return  # not a car's key base: nothing to follow
        with self._lock:
            self._cars.add(base)
        self._changed.set()

    def _follows(self, base: str) -> bool:
        return base in self.owned

    # ---- the worker's thread -----------------------------------------------------------
    def _run(self) -> None:
        next_health = time.monotonic()
        while not self._stop.is_set():
            if self._changed.wait(timeout=max(0.0, next_health - time.monotonic())):
                self._changed.clear()
                try:
                    self._rebalance()
                except Exception:  # the next change tries again; the cars held go on
                    log.exception("worker %s: taking or giving cars failed", self.id)
            if time.monotonic() >= next_health:
                with contextlib.suppress(Exception):  # the session may be closing
                    self._health_pub.put(json.dumps(self.health()).encode())
                next_health = time.monotonic() + self.health_period_s

    def _rebalance(self) -> None:
        """Follow exactly the cars the rule gives this worker over the live set."""
        with self._lock:
            members, cars = frozenset(self._members), frozenset(self._cars)
        mine = frozenset(c for c in cars if owner_of(c, members) == self.id)
        gained, lost = mine - self.owned, self.owned - mine
        if not gained and not lost:
            return
        self.owned = mine  # before subscribing: the live twin takes only what it owns
        now = time.time()
        for car in sorted(lost):
            self.twin.drop(car)
            self.events.append({"t_s": now, "car": car, "change": "given",
                                "workers": sorted(members)})
            log.info("worker %s gives %s (workers: %s)", self.id, car, ", ".join(sorted(members)))
        for car in sorted(gained):
            self.twin.follow(car)
            self.events.append({"t_s": now, "car": car, "change": "taken",
                                "workers": sorted(members)})
            log.info("worker %s takes %s (workers: %s)", self.id, car, ", ".join(sorted(members)))

    def health(self) -> dict:
        with self._lock:
            members, known = sorted(self._members), len(self._cars)
        return {"worker": self.id, "cars": sorted(self.owned), "workers": members,
                "known_cars": known, "params": self.twin.params_identity,
                "params_refused": self.twin.drops.total("refused parameter set"),
                "taken": sum(e["change"] == "taken" for e in self.events),
                "given": sum(e["change"] == "given" for e in self.events)}

    def close(self, drain_s: float = 60.0) -> None:
        """Leave the set first (the others take the cars at once), then work off what is
        queued and stop."""
        self._stop.set()
        self._thread.join(timeout=5)
        for entity in (self._token, self._discovery, self._member_sub, self._health_pub):
            with contextlib.suppress(Exception):  # the session may already be closed
                entity.undeclare()
        if self.params is not None:
            self.params.close()
        self.twin.close(drain_s)
