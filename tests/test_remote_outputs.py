"""The outputs of other workers' cars into the server's buffers
(:mod:`twin.server.remote_outputs`), taken from ring channels every poll: each block's
prediction and residual buffered in order, however many blocks a round takes; a batch
of another kind on the output key counted, never buffered. Real zenoh sessions on
loopback."""

import time

import numpy as np

from twin.bus import wire
from twin.bus.session import load_bus_config, open_session
from twin.bus.stream import BatchPublisher
from twin.procs import free_port
from twin.server.config import load_config
from twin.server.remote_outputs import RemoteOutputs

CAR = "rottweil/car7"


class Hub:
    """What RemoteOutputs needs of the live hub: whose car it is, and the buffer."""

    def __init__(self):
        self.blocks = []

    def followed_here(self, base: str) -> bool:
        return False

    def append_outputs(self, car, blocks):
        self.blocks += [(car, t0_ns, out.copy()) for t0_ns, _, out in blocks]


def _wait(cond, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not cond():
        assert time.monotonic() < deadline, f"no {what} within {timeout_s} s"
        time.sleep(0.01)


def test_every_block_is_buffered_in_order_and_a_bad_batch_is_counted():
    live = load_config()["live"]
    hub_end = f"tcp/127.0.0.1:{free_port()}"
    worker = open_session(load_bus_config().with_hub(hub_end), is_hub=True)
    server = open_session(load_bus_config().with_hub(hub_end), is_hub=False)
    hub, remote = Hub(), None
    key = f"twin/{CAR}/output/imu/cabin"
    try:
        remote = RemoteOutputs(server, hub, live["remote_poll_s"], live["remote_ring_batches"])
        out = BatchPublisher(worker, key, wire.TWIN_OUTPUT)
        _wait(lambda: out.matched, 10, "route to the server")
        rng = np.random.default_rng(7)
        sent = []
        for k in range(300):  # as fast as the twin's puts: many blocks a round
            block = rng.standard_normal((10, 12))
            out.publish(k * 10_000_000, 1_000_000, block)
            sent.append((k * 10_000_000, block))
        _wait(lambda: len(hub.blocks) == 300, 10, "300 blocks buffered")
        for (car, t0, got), (t0_sent, block) in zip(hub.blocks, sent, strict=True):
            assert car == f"multi/{CAR}" and t0 == t0_sent
            np.testing.assert_array_equal(got, block)
        assert remote.drops.as_dict() == {}
        # a worker that still publishes a lone residual (6 channels) on the output key
        BatchPublisher(worker, key, wire.KIND_BY_NAME["residual"]).publish(
            300 * 10_000_000, 1_000_000, np.zeros((10, 6)))
        _wait(lambda: sum(remote.drops.as_dict().get(key, {}).values()) == 1, 10,
              "the residual batch counted")
        assert len(hub.blocks) == 300
    finally:
        if remote is not None:
            remote.close()
        server.close()
        worker.close()
