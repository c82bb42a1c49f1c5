"""Options and lifetime shared by the bus processes (emulate, bridge, live)."""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from twin.bus.session import BusConfig, load_bus_config


def add_bus_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--bus", metavar="TOML", default=None,
                   help="bus settings (default: config/bus.toml)")
    p.add_argument("--hub", metavar="ENDPOINT", default=None,
                   help="the hub endpoint, e.g. tcp/127.0.0.1:7447 (overrides the settings)")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="stop after S seconds (default: run until SIGINT/SIGTERM)")
    p.add_argument("--json", action="store_true", help="print one JSON summary at the end")


def print_summary(args: argparse.Namespace, summary: dict, status: int = 0) -> int:
    """A bus command's end: its summary as JSON on stdout (``--json``) or on stderr;
    returns ``status``."""
    if args.json:
        from twin.cli import print_json
        print_json(summary)
    else:
        print(summary, file=sys.stderr)
    return status


def bus_config(args: argparse.Namespace) -> BusConfig:
    return load_bus_config(args.bus).with_hub(args.hub)


def stop_event(duration_s: float | None) -> threading.Event:
    """Set on SIGINT or SIGTERM, or after ``duration_s``."""
    stop = threading.Event()
    set_on_signals(stop)
    if duration_s is not None:
        threading.Timer(duration_s, stop.set).start()
    return stop


def set_on_signals(event: threading.Event) -> None:
    """SIGINT and SIGTERM set ``event``.

    The handler hands the ``set`` to a new thread: a handler runs on the main thread
    between two bytecodes, possibly inside ``event.set()`` itself (a second SIGTERM
    during the first one's ``set``, as a stopping parent and its death signal send),
    and ``Event.set`` takes a lock that is not reentrant: done on the main thread, that
    deadlocks the process for good.
    """
    def handler(signum, frame):
        threading.Thread(target=event.set, name="twin-stop", daemon=True).start()
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, handler)
