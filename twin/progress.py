"""What a long command tells the user while it runs, on stderr.

:class:`Progress` follows the steps of a long command: given the log lines of a benchmark
(its ``log=`` callback) it passes each on and adds, where the line says ``k of N`` or
``k/N``, the time elapsed and an estimate of what is left of that stage; between lines it
prints a status line every ``[progress] interval_s`` of ``config/cli.toml``, so that no
stage (a first recording that takes minutes) is silent. A command that ends within that
interval prints nothing of its own.

:func:`watch_for_data` warns once when a bus command has received nothing after
``[bus] no_data_warning_s``.
"""

from __future__ import annotations

import os
import re
import sys
import threading
import time
from collections.abc import Callable

from twin.cli_settings import load_cli_settings

# "recording 3 of 12", "diagnosis 3/12": the stage is the word before the count
_COUNT = re.compile(r"([A-Za-z]+)\s+(\d+)\s*(?:/|of)\s*(\d+)\b")


# the status thread prints under its Progress's lock; a benchmark's process pool forks while
# it runs, and a child forked in the middle of a print would inherit stderr's buffer locked
_ACTIVE: set[Progress] = set()


def _before_fork() -> None:
    for p in _ACTIVE:
        p._lock.acquire()


def _after_fork_in_parent() -> None:
    for p in _ACTIVE:
        p._lock.release()


def _after_fork_in_child() -> None:
    for p in _ACTIVE:  # the status thread does not exist in the child
        p._lock = threading.Lock()
    _ACTIVE.clear()


os.register_at_fork(before=_before_fork, after_in_parent=_after_fork_in_parent,
                    after_in_child=_after_fork_in_child)


def duration_text(seconds: float) -> str:
    """``42 s``, ``3 min 05 s``, ``1 h 02 min``."""
    s = int(round(max(0.0, seconds)))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


class Progress:
    """Status of a long command on ``stream`` (stderr): use as a context manager.

    Parameters
    ----------
    what : the command, the prefix of every line (``twin gap benchmark``).
    interval_s : seconds between status lines while nothing else is said (default
        ``[progress] interval_s``).
    stream : where the lines go (default ``sys.stderr``).
    clock : seconds, monotonic (tests give their own).
    """

    def __init__(self, what: str, interval_s: float | None = None, stream=None,
                 clock: Callable[[], float] = time.monotonic):
        self.what = what
        self.interval_s = (load_cli_settings()["progress"]["interval_s"]
                           if interval_s is None else interval_s)
        self.stream = stream
        self.clock = clock
        self.t0 = clock()
        self.stage: str | None = None
        self.done = 0
        self.total: int | None = None
        self._stage_t0 = self.t0
        self._step_t = self.t0
        self._said_t = self.t0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._beat, name="twin-progress", daemon=True)

    def __enter__(self) -> Progress:
        _ACTIVE.add(self)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        _ACTIVE.discard(self)

    # ---- what the command says -------------------------------------------------------
    def log(self, message: str) -> None:
        """A log line of the command (a benchmark's ``log=``): printed, with the
        elapsed time and what is left where it counts ``k of N``."""
        with self._lock:
            now = self.clock()
            m = _COUNT.search(message)
            if m:
                self._count(m.group(1).lower(), int(m.group(2)), int(m.group(3)), now)
                message = f"{message}  [{self._times(now)}]"
            self._say(message, now)

    def step(self, stage: str, done: int, total: int, note: str = "") -> None:
        """``done`` of ``total`` of ``stage`` finished (a loop of the command's own)."""
        self.log(f"{stage} {done} of {total}" + (f": {note}" if note else ""))

    def status(self) -> str:
        """The status line: stage, k of N, elapsed, left."""
        now = self.clock()
        if self.stage is None:
            return f"{self.what}: {duration_text(now - self.t0)} elapsed"
        return f"{self.what}: {self.stage} {self.done} of {self.total}, {self._times(now)}"

    # ---- inside ------------------------------------------------------------------------
    def _count(self, stage: str, done: int, total: int, now: float) -> None:
        if stage != self.stage:
            # a new stage starts where the last counted step of the one before ended
            self.stage, self._stage_t0 = stage, self._step_t
        self.done, self.total, self._step_t = done, total, now

    def _times(self, now: float) -> str:
        text = f"{duration_text(now - self.t0)} elapsed"
        if self.done and self.total:
            per_step = (self._step_t - self._stage_t0) / self.done
            left = max(0.0, per_step * (self.total - self.done) - (now - self._step_t))
            text += f", about {duration_text(left)} left" if self.done < self.total \
                else f", {self.stage} done"
        return text

    def _say(self, line: str, now: float) -> None:
        print(line, file=self.stream or sys.stderr, flush=True)
        self._said_t = now

    def _beat(self) -> None:
        while not self._stop.wait(min(1.0, self.interval_s)):
            with self._lock:
                now = self.clock()
                if now - self._said_t >= self.interval_s:
                    self._say(self.status(), now)


def no_data_after_s() -> float:
    """``[bus] no_data_warning_s`` of ``config/cli.toml``."""
    return load_cli_settings()["bus"]["no_data_warning_s"]


def watch_for_data(received: Callable[[], bool], warning: str, stop: threading.Event,
                   after_s: float | None = None, stream=None) -> threading.Thread:
    """Print ``warning`` once, ``after_s`` (default :func:`no_data_after_s`) after now,
    unless ``received()`` is true by then or ``stop`` is set; the watching thread."""
    after_s = no_data_after_s() if after_s is None else after_s

    def watch() -> None:
        if not stop.wait(after_s) and not received():
            print(warning, file=stream or sys.stderr, flush=True)
    thread = threading.Thread(target=watch, name="twin-no-data", daemon=True)
    thread.start()
    return thread


def hub_text(cfg) -> str:
    """Where a bus command looks for data: ``router at ...`` or ``tower side at ...``."""
    return f"{'router' if cfg.mode == 'client' else 'tower side'} at {cfg.hub}"


def watch_bus(command: str, what: str, cfg, received: Callable[[], bool],
              stop: threading.Event) -> threading.Thread:
    """:func:`watch_for_data` with the bus commands' warning: ``twin record: no data on
    KEYS after 5 s: is the hub (router at ENDPOINT) reachable?``."""
    after_s = no_data_after_s()
    return watch_for_data(received, f"{command}: no data on {what} after {after_s:g} s: is "
                                    f"the hub ({hub_text(cfg)}) reachable?", stop, after_s)


def nothing_received(command: str, what: str, cfg, stream=None) -> int:
    """Say that a bus command ended having received nothing; its exit status, 1."""
    print(f"{command}: received nothing on {what} ({hub_text(cfg)}): exit status 1",
          file=stream or sys.stderr, flush=True)
    return 1
