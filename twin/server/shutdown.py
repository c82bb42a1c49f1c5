"""The stop of ``twin serve``: one deadline for every part, whatever state it is in.

The first SIGTERM or SIGINT starts the stop: the HTTP server stops accepting and waits
for open connections at most ``[shutdown] http_connections_s`` (a WebSocket client that
never reads never answers the close handshake), then each part is closed in turn on a
thread of its own and given what is left of ``deadline_s``; a part that misses it is
logged by name and abandoned (its threads are daemons; the emulator child gets SIGKILL).
A watchdog ends the process ``watchdog_grace_s`` after the deadline if the sequence is
stuck, and the process leaves by ``os._exit`` (threads that are not daemons, the
interpreter's own teardown cannot hold it). A second signal ends it at once (exit code 128 +
the signal).
"""

from __future__ import annotations

import contextlib
import logging
import os
import signal
import sys
import threading
import time

log = logging.getLogger("twin.server")

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class Shutdown:
    def __init__(self, settings: dict):
        self.settings = settings
        self.deadline_s = settings["deadline_s"]
        self.http_connections_s = settings["http_connections_s"]
        self.slow_part_s = settings["slow_part_s"]
        self.watchdog_grace_s = settings["watchdog_grace_s"]
        self.server = None  # the uvicorn.Server, once there is one
        self.emulator = None  # the EmulatorSupervisor, killed when the end is forced
        self.t0: float | None = None
        self.signals = 0
        self.abandoned: list[str] = []
        self._done = threading.Event()

    # ---- the start ---------------------------------------------------------------------
    def install(self) -> None:
        """Our handlers for SIGINT and SIGTERM (uvicorn's are not installed: see
        :func:`uvicorn_server`)."""
        for sig in SIGNALS:
            signal.signal(sig, self._on_signal)

    def _on_signal(self, sig: int, frame) -> None:
        self.signals += 1
        name = signal.Signals(sig).name
        if self.signals > 1:
            self.force(f"a second signal ({name})", 128 + sig)
        log.warning("%s: stopping (every part within %.1f s; a second signal ends it at "
                    "once)", name, self.deadline_s)
        self.begin()

    @property
    def requested(self) -> bool:
        return self.t0 is not None

    def begin(self) -> None:
        """Start the clock (a signal, or uvicorn ending on its own) and tell uvicorn."""
        if self.t0 is None:
            self.t0 = time.monotonic()
            threading.Thread(target=self._watchdog, name="stop-watchdog", daemon=True).start()
        server = self.server
        if server is not None:
            # read by uvicorn's shutdown when it starts waiting for the connections
            server.config.timeout_graceful_shutdown = min(self.http_connections_s,
                                                          self.remaining())
            server.should_exit = True

    def remaining(self) -> float:
        if self.t0 is None:
            return self.deadline_s
        return max(0.0, self.deadline_s - (time.monotonic() - self.t0))

    # ---- the parts ---------------------------------------------------------------------
    def part(self, name: str, close, *args) -> bool:
        """``close(*args)`` on a daemon thread, waited for what is left of the deadline;
        False (logged, abandoned) if it has not ended by then."""
        self.begin()
        budget = self.remaining()
        failed: list[BaseException] = []

        def work():
            try:
                close(*args)
            except Exception as exc:  # a part that fails must not keep the others open
                failed.append(exc)
                log.exception("stop: closing the %s failed", name)

        t = threading.Thread(target=work, name=f"stop-{name}", daemon=True)
        t0 = time.monotonic()
        t.start()
        t.join(budget)
        took = time.monotonic() - t0
        if t.is_alive():
            self.abandoned.append(name)
            log.error("stop: the %s did not end within %.2f s (what was left of the %.1f s "
                      "deadline): abandoned", name, budget, self.deadline_s)
            return False
        if took > self.slow_part_s:
            log.warning("stop: the %s took %.2f s", name, took)
        return not failed

    def http_done(self) -> None:
        """uvicorn has returned: log it like a part if it took long."""
        if self.t0 is not None:
            took = time.monotonic() - self.t0
            if took > self.slow_part_s:
                log.warning("stop: the HTTP server took %.2f s", took)

    # ---- the end -----------------------------------------------------------------------
    def finish(self) -> None:
        """The end of a stop that came this far: exit code 0 if every part ended, 1 if
        one was abandoned. By ``os._exit``: with every part closed the interpreter's own
        exit has nothing left to do, and on a busy machine it took seconds (module
        teardown, finalizers), or for ever with threads that are not daemons."""
        self._done.set()
        took = 0.0 if self.t0 is None else time.monotonic() - self.t0
        held = [t.name for t in threading.enumerate()
                if t.is_alive() and not t.daemon and t is not threading.main_thread()]
        if held:
            log.error("stop: threads %s still run: leaving without waiting for them",
                      ", ".join(held))
        print(f"twin serve: stopped in {took:.2f} s"
              + (f" (abandoned: {', '.join(self.abandoned)})" if self.abandoned else ""),
              file=sys.stderr, flush=True)
        _exit(1 if self.abandoned else 0)

    def force(self, why: str, code: int) -> None:
        """End now: SIGKILL the emulator child, one last line, ``os._exit``."""
        em = self.emulator
        if em is not None:
            em.kill_now()
        took = "" if self.t0 is None else f" {time.monotonic() - self.t0:.2f} s into the stop"
        log.error("%s%s: ended at once (exit code %d)", why, took, code)
        _exit(code)

    def _watchdog(self) -> None:
        limit_s = self.deadline_s + self.watchdog_grace_s
        if not self._done.wait(limit_s):
            self.force(f"stop: the stop's sequence still ran {limit_s:.1f} s after the "
                       "signal", 1)


def _exit(code: int) -> None:
    for stream in (sys.stderr, sys.stdout):
        with contextlib.suppress(Exception):
            stream.flush()
    os._exit(code)


def uvicorn_server(config):
    """A uvicorn.Server that leaves SIGINT and SIGTERM to :class:`Shutdown` (its own
    handlers would wait for every connection without bound and re-raise the signal
    afterwards, killing the process before the other parts are closed)."""
    import uvicorn

    class Server(uvicorn.Server):
        def capture_signals(self):
            return contextlib.nullcontext()

    return Server(config)
