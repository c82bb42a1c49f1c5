"""The live twin's input: zenoh ring channels that the stepping thread polls
(:mod:`twin.live.runner`). A twin that falls behind loses the oldest batches of a
channel, never the newest, and counts them."""

import threading
import time

import numpy as np

from twin import params as params_mod
from twin.bus import wire
from twin.bus.session import load_bus_config, open_session
from twin.bus.stream import BatchPublisher
from twin.live import runner
from twin.procs import free_port

KEY = "multi/rottweil/car1/imu/cabin"


def _wait(cond, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, f"no {what} within {timeout_s} s"
        time.sleep(0.01)


def test_a_twin_that_falls_behind_loses_the_oldest_batches_and_counts_them(monkeypatch):
    """A real zenoh session (loopback, no scouting). The stepping thread is held while
    200 batches arrive on a channel of 50: the newest 50 are taken, and the 149 lost
    after the first batch show as a gap on the key, counted in drops and in the
    stream's missing batches."""
    monkeypatch.setitem(runner.RING_CAPACITY, "selector", 50)
    session = open_session(load_bus_config().with_hub(f"tcp/127.0.0.1:{free_port()}"),
                           is_hub=True)
    live = None
    try:
        live = runner.LiveTwin(session, "multi/rottweil/*", params_mod.load())
        pub = BatchPublisher(session, KEY, wire.KIND_BY_NAME["imu"])
        row = np.tile([0.0, 0.0, 9.81, 0.0, 0.0, 0.0], (10, 1))
        pub.publish(0, 1_000_000, row)
        _wait(lambda: "multi/rottweil/car1" in live.cars, 10, "car")
        held, release = threading.Event(), threading.Event()
        live._do(lambda: (held.set(), release.wait(10)))  # the stepping thread busy
        assert held.wait(10)
        for k in range(1, 200):
            pub.publish(k * 10_000_000, 1_000_000, row)
        time.sleep(0.5)  # zenoh delivers them into the channel meanwhile
        release.set()
        guard = live.cars["multi/rottweil/car1"].guards
        _wait(lambda: KEY in guard and guard[KEY].last_seq == 199, 10, "last batch")
        assert guard[KEY].missing_batches == 149, guard[KEY].missing_batches
        assert live.drops.as_dict()[KEY]["gap"] == 149
        assert guard[KEY].accepted == 51  # the first and the newest 50
    finally:
        if live is not None:
            live.close(drain_s=1.0)
        session.close()
