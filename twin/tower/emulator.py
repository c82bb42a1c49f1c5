"""``twin emulate``: the tower emulator, a separate process that plays the hardware.

It runs the plant in real time (or as fast as asked), publishes the sensor batches on
the car's keys with the bridge's batching, jitter and dropouts, and obeys actuator
commands from the bus within the scenario's safety limits. With ``--udp`` its sensor
frames go as UDP datagrams to a ``twin bridge`` instead, which publishes them: the
whole hardware path, sensors, bridge, zenoh, twin.
"""

from __future__ import annotations

import logging
import socket
import threading
import time

import numpy as np

from twin.bus import wire
from twin.bus.keys import CarKeys
from twin.bus.stream import BatchPublisher, DropLog, StreamGuard
from twin.tower import udp
from twin.tower.excitation import ScenarioExcitation
from twin.tower.plant import SensorBlock, TowerPlant
from twin.tower.safety import CommandChannel
from twin.tower.scenario import Scenario

log = logging.getLogger("twin.tower")


STREAM_KINDS = {"cabin": "imu", "sledge": "imu", "actuator1": "actuator_state",
                "actuator2": "actuator_state", "travel": "travel"}


def stream_kind(name: str) -> wire.Kind:
    return wire.KIND_BY_NAME[STREAM_KINDS[name]]


def block_streams(block: SensorBlock) -> dict[str, np.ndarray]:
    """The samples of one block by stream name."""
    return {"cabin": block.cabin, "sledge": block.sledge, "actuator1": block.actuator[:, 0],
            "actuator2": block.actuator[:, 1], "travel": block.travel}


def stream_keys(keys: CarKeys) -> dict[str, str]:
    return {"cabin": keys.imu("cabin"), "sledge": keys.imu("sledge"),
            "actuator1": keys.actuator_state(1), "actuator2": keys.actuator_state(2),
            "travel": keys.travel}


class Emulator:
    """The plant, its command interface and its publishers."""

    def __init__(self, scenario: Scenario, session=None, udp_target=None, params=None,
                 tower: str | None = None, car: str | None = None):
        self.scenario = scenario
        self.plant = TowerPlant(scenario, params)
        self.keys = CarKeys(tower or scenario["car"]["tower"], car or scenario["car"]["car"])
        self.drops = DropLog()
        safety = scenario["safety"]
        self.commands = [CommandChannel(self.keys.actuator_command(i), safety,
                                        self.plant.dt_s, self.drops) for i in (1, 2)]
        self.excitation = ScenarioExcitation(scenario["excitation"],
                                             safety["standstill_speed_m_s"])
        self.batch = scenario["sensors"]["batch_samples"]
        self.jitter_s = scenario["bridge"]["jitter_ms"] * 1e-3
        self.dropout = scenario["bridge"]["dropout_probability"]
        self.rng = np.random.default_rng(scenario.seed + 1000)
        self.session = session
        self.udp_target = udp_target
        self.publishers: dict[str, BatchPublisher] = {}
        self.udp_seq: dict[str, int] = {}
        self.sent = 0
        self.dropped_by_bridge = 0
        self._speed = 0.0
        self._subs = []
        if udp_target is not None:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if session is not None:
            if udp_target is None:
                for name, key in stream_keys(self.keys).items():
                    self.publishers[name] = BatchPublisher(session, key, stream_kind(name))
            self._subscribe_commands()

    def _subscribe_commands(self) -> None:
        kind = wire.KIND_BY_NAME["actuator_command"]
        for i, ch in enumerate(self.commands):
            guard = StreamGuard(ch.key, self.drops, kind)

            def on_command(sample, ch=ch, guard=guard):
                batch = guard.check(bytes(sample.payload.to_bytes()))
                if batch is not None:
                    ch.offer(batch.data[:, 0], self._speed)
            self._subs.append(self.session.declare_subscriber(self.keys.actuator_command(i + 1),
                                                              on_command))

        def on_abort(sample):
            text = bytes(sample.payload.to_bytes()).strip().lower()
            for ch in self.commands:
                if text == b"reset":
                    ch.reset()
                else:
                    ch.abort()
            log.warning("%s: %s", self.keys.abort, "reset" if text == b"reset" else "ABORT")
        self._subs.append(self.session.declare_subscriber(self.keys.abort, on_abort))

    def step_block(self) -> SensorBlock:
        n = self.batch
        k0 = self.plant.k + 1
        _, v, _ = self.plant.travel_at(k0, n)
        t = (k0 + np.arange(n)) * self.plant.dt_s
        f = self.excitation.forces(t, v, self.plant.dt_s)
        for i, ch in enumerate(self.commands):
            f[:, i] += ch.next_setpoints(n)
        self._speed = float(v[-1])
        return self.plant.advance(f)

    def emit(self, block: SensorBlock) -> None:
        """Publish one block (or send it to the bridge), with the bridge's dropouts."""
        for name, data in block_streams(block).items():
            if self.dropout and self.rng.random() < self.dropout:
                self.dropped_by_bridge += 1
                self._skip(name)
                continue
            if self.udp_target is not None:
                seq = self.udp_seq.get(name, 0)
                self.sock.sendto(udp.pack_frame(udp.STREAM_IDS[name], seq, block.t0_ns,
                                                block.dt_ns, data), self.udp_target)
                self.udp_seq[name] = (seq + 1) & 0xFFFFFFFF
            else:
                self.publishers[name].publish(block.t0_ns, block.dt_ns, data)
            self.sent += 1

    def _skip(self, name: str) -> None:
        if self.udp_target is not None:
            self.udp_seq[name] = (self.udp_seq.get(name, 0) + 1) & 0xFFFFFFFF
        else:
            self.publishers[name].seq = (self.publishers[name].seq + 1) & 0xFFFFFFFF

    def run(self, duration_s: float | None, speed: float = 1.0,
            stop: threading.Event | None = None) -> dict:
        """Run paced at ``speed`` times real time (0: as fast as possible)."""
        stop = stop or threading.Event()
        block_s = self.batch * self.plant.dt_s
        start = time.perf_counter()
        blocks = 0
        while not stop.is_set():
            if duration_s is not None and blocks * block_s >= duration_s:
                break
            block = self.step_block()
            blocks += 1
            if speed > 0:
                due = start + blocks * block_s / speed + self.rng.uniform(0, self.jitter_s)
                delay = due - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
            self.emit(block)
        return {"blocks": blocks, "samples": blocks * self.batch, "messages": self.sent,
                "dropped_by_bridge": self.dropped_by_bridge,
                "wall_s": time.perf_counter() - start,
                "commands_accepted": [c.accepted_batches for c in self.commands],
                "drops": self.drops.as_dict()}

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        for pub in self.publishers.values():
            pub.undeclare()
