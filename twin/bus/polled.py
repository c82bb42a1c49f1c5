"""Subscriptions whose samples zenoh queues in ring channels and one thread takes every
``period_s``: for consumers that do not need each sample the moment it comes (a view's
buffers, a bench's counter).

A Python callback per sample costs a thread's wake-up and a wait for the interpreter
lock each (30 to 45 us of CPU on the machines measured, more than handling the sample);
a poll every ``period_s`` costs one wake-up for all the samples that came meanwhile. A
channel that overflows loses its oldest samples: a consumer of batches sees that as a
gap in their sequence numbers and counts it (:class:`twin.bus.stream.StreamGuard`).
The live twin, which steps on every batch at once, polls its own channels
(:mod:`twin.live.runner`).
"""

from __future__ import annotations

import contextlib
import logging
import threading
from collections.abc import Callable

log = logging.getLogger("twin.bus")


class PolledSubscriptions:
    """Ring-channel subscriptions on ``key_exprs``, taken in that order every
    ``period_s`` by a thread of their own: ``on_round(samples)`` gets one list of
    samples per key expression (in arrival order) for each round that took any.

    Parameters
    ----------
    session : an open zenoh session.
    key_exprs : what to subscribe to, each through a channel of its own.
    on_round : called on the polling thread; an exception in it is logged, the polling
        goes on.
    period_s : s, the pause between two rounds.
    capacity : samples each channel holds; beyond them it loses its oldest.
    name : the thread's name.
    """

    def __init__(self, session, key_exprs: list[str],
                 on_round: Callable[[list[list]], None], period_s: float, capacity: int,
                 name: str):
        import zenoh
        if not period_s > 0 or capacity < 1:
            raise ValueError(f"period_s {period_s} must be > 0 and capacity {capacity} >= 1")
        self.period_s = period_s
        self._on_round = on_round
        self._subs = [session.declare_subscriber(k, zenoh.handlers.RingChannel(capacity))
                      for k in key_exprs]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.period_s):
            self._round()
        self._round()  # what came before close

    def _round(self) -> int:
        """Take what every channel holds and hand it to ``on_round``: how many samples."""
        taken = []
        for sub in self._subs:
            got = []
            try:
                while (sample := sub.try_recv()) is not None:
                    got.append(sample)
            except Exception:  # a channel zenoh closed (the session went): nothing more
                log.debug("%s: a channel is closed", self._thread.name)
            taken.append(got)
        n = sum(map(len, taken))
        if n:
            try:
                self._on_round(taken)
            except Exception:  # never the end of the thread that feeds the consumer
                log.exception("%s: a round of samples failed", self._thread.name)
        return n

    def close(self) -> None:
        """Take what is left, stop the thread and undeclare the subscriptions."""
        self._stop.set()
        self._thread.join(timeout=5)
        for sub in self._subs:
            with contextlib.suppress(Exception):  # the session may already be closed
                sub.undeclare()
