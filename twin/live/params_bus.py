"""Parameter sets on the bus: the server announces the set in force, every worker runs it.

The key is ``twin/@params`` (a verbatim chunk, as ``twin/@workers``: no car's wildcard
and no recorder of ``twin/**`` sees it). The server (:class:`ParamsAnnouncer`, on its
version store) puts the set on it whenever another comes into force, and answers queries
on it with the set in force, so a worker that starts later runs it from the start. A
worker (:class:`ParamsFollower`) subscribes, then asks; a query can come back empty while
the new session has not yet learnt of the server's queryable (zenoh answers "no one" at
once then), so it asks again, briefly before its first car and then in the background
with a growing pause, until it has heard a set. It takes each announcement
newer than the one it runs, unless it names the set it runs already (a restarted server
announces its set again: the twins go on). A payload that is not a valid set is
refused: counted and logged, and the set in force stays.

Payload: JSON ``{"schema": "multi-twin.params.v1", "version": <the server's version
number>, "digest": <of the values>, "announced_ns": <wall clock>, "tree": {...}}``. Every
car's health names the set its twin runs (``params``: version and digest), so a fleet
shows at a glance which twins lag behind. A worker that never heard an announcement runs
its own file, with version null and that file's digest.
"""

from __future__ import annotations

import hashlib
import json
import logging
import threading
import time

from twin import params as params_mod
from twin.bus.keys import PARAMS_KEY
from twin.errors import InputError

log = logging.getLogger("twin.live.params")

SCHEMA = "multi-twin.params.v1"
QUERY_TIMEOUT_S = 2.0  # one query's wait for the server's answer
STARTUP_ASK_S = 1.0  # how long a worker asks before its first car is built
RETRY_FIRST_S = 0.1  # the pause between two queries, doubled after each ...
RETRY_MAX_S = 5.0  # ... up to this


def digest(params: params_mod.Params) -> str:
    """16 hex digits of SHA-256 over the values in canonical JSON: equal sets, equal
    digests, on any machine."""
    text = json.dumps(params.values, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def identity(params: params_mod.Params, version: int | None = None) -> dict:
    """What a twin reports of the set it runs: ``{"version", "digest"}``."""
    return {"version": version, "digest": digest(params)}


def encode(params: params_mod.Params, version: int) -> bytes:
    return json.dumps({"schema": SCHEMA, "version": version, "digest": digest(params),
                       "announced_ns": time.time_ns(), "tree": params.to_tree()}).encode()


def decode(payload: bytes) -> tuple[params_mod.Params, int, int]:
    """(set, version, announcement time in ns); InputError saying what is wrong."""
    try:
        doc = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{PARAMS_KEY}: not JSON ({exc})") from None
    if not isinstance(doc, dict) or doc.get("schema") != SCHEMA:
        raise InputError(f"{PARAMS_KEY}: not a {SCHEMA} object")
    version, announced = doc.get("version"), doc.get("announced_ns")
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in (version, announced)):
        raise InputError(f"{PARAMS_KEY}: 'version' and 'announced_ns' must be integers")
    if not isinstance(doc.get("tree"), dict):
        raise InputError(f"{PARAMS_KEY}: 'tree' must be the parameter tree")
    params = params_mod.from_tree(doc["tree"], f"{PARAMS_KEY} version {version}")
    if doc.get("digest") != digest(params):
        raise InputError(f"{PARAMS_KEY}: version {version}: the digest does not match "
                         "the values")
    return params, version, announced


class ParamsAnnouncer:
    """Puts the server's set in force on the bus at every change, and answers queries
    with it. ``store``: a :class:`twin.server.params_store.ParamsStore`."""

    def __init__(self, session, store):
        self.store = store
        self._lock = threading.Lock()
        self._payload = self._current()
        self._pub = session.declare_publisher(PARAMS_KEY)
        self._queryable = session.declare_queryable(PARAMS_KEY, self._on_query)
        store.on_change(lambda _params: self.announce())
        self.announce()

    def _current(self) -> bytes:
        version = self.store.current
        return encode(version.params, version.number)

    def announce(self) -> None:
        with self._lock:
            self._payload = self._current()
            payload = self._payload
        self._pub.put(payload)

    def _on_query(self, query) -> None:
        with self._lock:
            payload = self._payload
        query.reply(PARAMS_KEY, payload)


class ParamsFollower:
    """Runs the sets announced on the bus: ``apply(params, version)`` for each one newer
    than the last applied; a bad one is counted in ``drops`` (:class:`DropLog`)."""

    def __init__(self, session, apply, drops):
        self.apply = apply
        self.drops = drops
        self.applied_ns = -1
        self.applied: tuple[int, str] | None = None  # (version, digest) last applied
        self._lock = threading.Lock()
        self._session = session
        self._heard = threading.Event()  # a valid set arrived, by query or announcement
        self._closed = threading.Event()
        self._sub = session.declare_subscriber(PARAMS_KEY, self._on_sample)
        pause_s = RETRY_FIRST_S
        deadline = time.monotonic() + STARTUP_ASK_S
        while not self._ask() and time.monotonic() + pause_s < deadline:
            self._closed.wait(pause_s)
        self._asker = None
        if not self._heard.is_set():
            self._asker = threading.Thread(target=self._keep_asking, args=(pause_s,),
                                           name="params-ask", daemon=True)
            self._asker.start()

    @property
    def asking(self) -> bool:
        """Whether it still asks in the background (no set heard yet)."""
        return self._asker is not None and self._asker.is_alive()

    def _ask(self) -> bool:
        """One query for the set in force; True once a set has been heard."""
        for reply in self._session.get(PARAMS_KEY, timeout=QUERY_TIMEOUT_S):
            try:
                payload = reply.ok.payload.to_bytes()
            except Exception:  # an error reply carries no set
                continue
            self._take(payload)
        return self._heard.is_set()

    def _keep_asking(self, pause_s: float) -> None:
        while not self._closed.wait(pause_s):
            try:
                if self._ask():
                    return
            except Exception:  # the session closing under the query
                if not self._closed.is_set():
                    log.warning("asking for the parameter set on %s failed", PARAMS_KEY,
                                exc_info=True)
                return
            pause_s = min(2 * pause_s, RETRY_MAX_S)

    def _on_sample(self, sample) -> None:
        self._take(sample.payload.to_bytes())

    def _take(self, payload: bytes) -> None:
        try:
            params, version, announced = decode(payload)
        except InputError as exc:
            self.drops.add(PARAMS_KEY, "refused parameter set", str(exc))
            return
        self._heard.set()
        same = (version, digest(params))
        with self._lock:
            if announced <= self.applied_ns:
                return  # an older announcement, arrived late (the query's answer)
            self.applied_ns = announced
            if same == self.applied:
                return  # the set running (a restarted server announces it again)
            self.applied = same
        log.info("parameter set version %d from the bus", version)
        self.apply(params, version)

    def close(self) -> None:
        self._closed.set()
        if self._asker is not None:
            self._asker.join(QUERY_TIMEOUT_S + 1.0)
        try:
            self._sub.undeclare()
        except Exception:  # the session may be closing
            log.debug("undeclaring %s", PARAMS_KEY, exc_info=True)
