"""``twin emulate --cars N``: several cars in one emulator process, each on its own keys.

A real ``twin emulate --cars 3`` subprocess is the hub on a free loopback port; this
test process subscribes as a peer and checks that every stream of every car arrives
whole: sequence numbers 0, 1, 2, ... without a gap, sensor time advancing one batch per
message, and each car its own plant (different noise and rails).
"""

from __future__ import annotations

import threading
from collections import defaultdict

import numpy as np
import pytest
from path_helpers import cleanup, hub_endpoint, twin

from twin.bus import wire
from twin.bus.session import load_bus_config, open_session
from twin.tower.emulator import Fleet, car_names
from twin.tower.scenario import load_scenario

CARS = 3
DURATION_S = 2.0
STREAMS = ("imu/cabin", "imu/sledge", "actuator/1/state", "actuator/2/state", "travel")


class Collector:
    """Decoded batches by key, from a zenoh subscriber on ``multi/**``."""

    def __init__(self, hub: str):
        self.batches: dict[str, list[wire.Batch]] = defaultdict(list)
        self.lock = threading.Lock()
        self.session = open_session(load_bus_config().with_hub(hub), is_hub=False)
        self.sub = self.session.declare_subscriber("multi/**", self._on_sample)

    def _on_sample(self, sample) -> None:
        batch = wire.decode(bytes(sample.payload.to_bytes()))
        with self.lock:
            self.batches[str(sample.key_expr)].append(batch)

    def close(self) -> dict[str, list[wire.Batch]]:
        self.session.close()
        with self.lock:
            return dict(self.batches)


@pytest.fixture(scope="module")
def run_three_cars():
    hub = hub_endpoint()
    em, col = None, None
    try:
        em = twin("emulate", "--cars", CARS, "--duration", DURATION_S, "--speed", 2,
                  "--hub", hub, "--wait", 30, "--peers", 1, "--json")
        em.wait_line("twin emulate:")
        col = Collector(hub)
        em.wait_line("subscribers ready")
        summary = em.json(timeout_s=60)
    finally:
        cleanup(em)
        batches = col.close() if col is not None else {}
    return summary, batches


@pytest.mark.integration
def test_every_stream_of_every_car_arrives(run_three_cars):
    summary, batches = run_three_cars
    expected = {f"multi/rottweil/{car}/{s}" for car in car_names(CARS) for s in STREAMS}
    assert set(batches) == expected
    n_blocks = int(round(DURATION_S * 100))  # 1 kHz in batches of 10
    assert summary["blocks"] == n_blocks
    assert summary["messages"] == CARS * len(STREAMS) * n_blocks
    assert summary["cars_n"] == CARS
    for key, bs in batches.items():
        assert len(bs) == n_blocks, key


@pytest.mark.integration
def test_sequence_numbers_and_sensor_time_are_contiguous(run_three_cars):
    _, batches = run_three_cars
    for key, bs in batches.items():
        seqs = np.array([b.seq for b in bs])
        assert np.array_equal(seqs, np.arange(len(bs))), key
        step = np.diff([b.t0_ns for b in bs])
        expected = bs[0].dt_ns * len(bs[0].data)
        assert np.all(np.abs(step - expected) <= 1), key


@pytest.mark.integration
def test_each_car_is_its_own_plant(run_three_cars):
    _, batches = run_three_cars
    cabin = [np.vstack([b.data for b in batches[f"multi/rottweil/{car}/imu/cabin"]])
             for car in car_names(CARS)]
    for a, b in zip(cabin, cabin[1:], strict=False):
        assert a.shape == b.shape
        assert not np.allclose(a, b)
        assert abs(np.mean(a[:, 2]) - np.mean(b[:, 2])) < 0.05  # the same car at rest


@pytest.mark.slow
def test_larger_plant_steps_give_the_same_batches(params):
    """--step-batches 10: the same sensor times and noise-free motion, batch by batch."""
    scenario = load_scenario()
    one = Fleet(scenario, None, params, "rottweil", 2, step_batches=1)
    ten = Fleet(scenario, None, params, "rottweil", 2, step_batches=10)
    blocks_one = [one._compute() for _ in range(20)]
    blocks_ten = [ten._compute() for _ in range(2)]
    for car in range(2):
        a = [step[car][0] for step in blocks_one]
        b = [blk for step in blocks_ten for blk in step[car]]
        assert [x.t0_ns for x in a] == [x.t0_ns for x in b]
        np.testing.assert_allclose(np.vstack([x.truth_cabin for x in a]),
                                   np.vstack([x.truth_cabin for x in b]), atol=1e-9)
        assert all(len(x.cabin) == 10 for x in b)
