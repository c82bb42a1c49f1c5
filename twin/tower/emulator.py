"""``twin emulate``: the tower emulator, a separate process that plays the hardware.

It runs the plant in real time (or as fast as asked), publishes the sensor batches on
the car's keys with the bridge's batching, jitter and dropouts, and obeys actuator
commands from the bus within the scenario's safety limits. With ``--udp`` its sensor
batches go as UDP datagrams (:mod:`twin.tower.udp`) to a ``twin bridge`` instead,
which publishes them: the whole hardware path, sensors, bridge, zenoh, twin.
"""

from __future__ import annotations

import logging
import threading
import time

import numpy as np

from twin.bus import wire
from twin.bus.keys import CarKeys
from twin.bus.stream import BatchPublisher, DropLog, StreamGuard, announce_car
from twin.tower import udp
from twin.tower.excitation import ScenarioExcitation
from twin.tower.plant import SensorBlock, TowerPlant, make_plant
from twin.tower.safety import CommandChannel
from twin.tower.scenario import Scenario

log = logging.getLogger("twin.tower")


FRAME = wire.CAR_FRAME_STREAM  # every sensor stream side by side, one batch a block


def block_streams(block: SensorBlock) -> dict[str, np.ndarray]:
    """The samples of one block by stream name."""
    return {"cabin": block.cabin, "sledge": block.sledge, "actuator1": block.actuator[:, 0],
            "actuator2": block.actuator[:, 1], "travel": block.travel}


def block_frame(block: SensorBlock) -> np.ndarray:
    """The samples of one block as one car frame (:data:`twin.bus.wire.CAR_FRAME`)."""
    return np.hstack(list(block_streams(block).values()))


def block_parts(block: SensorBlock, layout: str) -> dict[str, np.ndarray]:
    """What one block is sent as in ``layout`` (``[bridge] layout``), by stream name."""
    return block_streams(block) if layout == "streams" else {FRAME: block_frame(block)}


def block_batches(block: SensorBlock, layout: str, seq: int, publish_ns: int = 0
                  ) -> dict[str, wire.Batch]:
    """One block as the wire batches ``layout`` sends it in, by stream name, each numbered
    ``seq`` (a gateway numbers each stream's batches, one a block) and stamped
    ``publish_ns``."""
    return {name: wire.Batch(wire.STREAM_KIND[name], seq, block.t0_ns, block.dt_ns, data,
                             publish_ns)
            for name, data in block_parts(block, layout).items()}


def stream_keys(keys: CarKeys) -> dict[str, str]:
    """The keys of a car's five sensor streams, by stream name."""
    return {stream: keys.sensor(stream) for stream in wire.SENSOR_STREAM_KINDS}


def layout_keys(keys: CarKeys, layout: str) -> dict[str, str]:
    """The keys a car publishes on in ``layout``, by stream name."""
    return stream_keys(keys) if layout == "streams" else {FRAME: keys.frame}


class Emulator:
    """The plant, its command interface and its publishers."""

    def __init__(self, scenario: Scenario, session=None, udp_target=None, params=None,
                 tower: str | None = None, car: str | None = None):
        self.scenario = scenario
        self.plant = make_plant(scenario, params)  # [plant] model: native or mujoco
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
        self.layout = scenario["bridge"]["layout"]  # one of LAYOUTS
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
            self.sock, self.udp_target = udp.sending_socket(*udp_target, "--udp")
        if session is not None:
            if udp_target is None:
                for name, key in layout_keys(self.keys, self.layout).items():
                    self.publishers[name] = BatchPublisher(session, key, wire.STREAM_KIND[name])
                self._subs.append(announce_car(session, self.keys.base))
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
        for name, data in block_parts(block, self.layout).items():
            if self.dropout and self.rng.random() < self.dropout:
                self.dropped_by_bridge += 1
                self._skip(name)
                continue
            if self.udp_target is not None:
                seq = self.udp_seq.get(name, 0)
                batch = wire.Batch(wire.STREAM_KIND[name], seq, block.t0_ns, block.dt_ns, data,
                                   time.time_ns(), stream=name)
                self.sock.sendto(wire.encode(batch), self.udp_target)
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


# ---- several cars in one process (``twin emulate --cars N``) -------------------------

def car_names(n_cars: int) -> list[str]:
    """``car1`` .. ``carN``."""
    return [f"car{i}" for i in range(1, n_cars + 1)]


def car_scenario(scenario: Scenario, index: int) -> Scenario:
    """The scenario of the car at ``index`` (0-based): its own seed, seed + index, so
    every car gets its own rails, noise and jitter; car 0 is the single-car emulator's."""
    if index == 0:
        return scenario
    return scenario.with_effects(scenario.effects, seed=scenario.seed + index)


def split_block(block: SensorBlock, k0: int, batch: int, plant: TowerPlant
                ) -> list[SensorBlock]:
    """A block of several sensor batches (its first sample is sample ``k0``) as the
    batches the bridge sends, each stamped as if the plant had made it alone."""
    out = []
    for j in range(0, len(block.cabin), batch):
        part = slice(j, j + batch)
        out.append(SensorBlock(plant.clock.ns((k0 + j) * plant.dt_s), block.dt_ns,
                               block.cabin[part], block.sledge[part], block.actuator[part],
                               block.travel[part], block.truth_cabin[part],
                               block.force_applied[part], block.truth_sledge[part]))
    return out


class Fleet:
    """``n_cars`` emulated cars (car1..carN of ``tower``) in one process and one zenoh
    session: each its own plant (scenario seed + index), command channels and
    publishers, all on the sensor clock's batch period with each car's own jitter.

    ``step_batches`` sensor batches are computed per plant call (1: the single-car
    emulator's behaviour). More amortize the plant's per-call cost over more samples;
    the batches are still published one by one at their due times, but commands from
    the bus are taken up only once per plant call. If the cars cannot keep up with real
    time, the lateness is measured and reported (``behind_s_max``), never hidden.
    """

    def __init__(self, scenario: Scenario, session, params, tower: str, n_cars: int,
                 step_batches: int = 1):
        if n_cars < 1 or step_batches < 1:
            raise ValueError("n_cars and step_batches must be >= 1")
        self.cars = [Emulator(car_scenario(scenario, i), session, None, params, tower, name)
                     for i, name in enumerate(car_names(n_cars))]
        self.step_batches = step_batches
        self.batch = self.cars[0].batch
        self.block_s = self.batch * self.cars[0].plant.dt_s

    @property
    def publishers(self) -> dict[str, BatchPublisher]:
        """Every car's publishers by key (as :attr:`Emulator.publishers` by stream)."""
        return {p.key: p for em in self.cars for p in em.publishers.values()}

    def describe(self) -> str:
        keys = self.cars[0].keys
        last = self.cars[-1].keys.car
        return keys.base if len(self.cars) == 1 else f"{keys.base}..{last}"

    def _compute(self) -> list[list[SensorBlock]]:
        """The next ``step_batches`` batches of every car: [car][batch]."""
        if self.step_batches == 1:
            return [[em.step_block()] for em in self.cars]
        return [self._compute_car(em) for em in self.cars]

    def _compute_car(self, em: Emulator) -> list[SensorBlock]:
        k0 = em.plant.k + 1
        saved, em.batch = em.batch, self.batch * self.step_batches
        try:
            block = em.step_block()
        finally:
            em.batch = saved
        return split_block(block, k0, self.batch, em.plant)

    def _emit_due(self, blocks: list[SensorBlock], due_s: float, speed: float) -> float:
        """Publish one batch per car at its due time plus the car's jitter; how late
        the last one went out (s, 0 if on time)."""
        if speed > 0:
            dues = [due_s + em.rng.uniform(0, em.jitter_s) for em in self.cars]
        else:
            dues = [0.0] * len(self.cars)
        late = 0.0
        for i in sorted(range(len(self.cars)), key=dues.__getitem__):
            delay = dues[i] - time.perf_counter()
            if delay > 5e-5:
                time.sleep(delay)
            elif speed > 0:
                late = max(late, -delay)
            self.cars[i].emit(blocks[i])
        return late

    def run(self, duration_s: float | None, speed: float = 1.0,
            stop: threading.Event | None = None) -> dict:
        """Run paced at ``speed`` times real time (0: as fast as possible)."""
        stop = stop or threading.Event()
        start, cpu0 = time.perf_counter(), time.process_time()
        sent_blocks, behind, late_batches = 0, 0.0, 0
        while not stop.is_set() and not self._done(sent_blocks, duration_s):
            per_car = self._compute()
            for j in range(self.step_batches):
                if stop.is_set() or self._done(sent_blocks, duration_s):
                    break
                sent_blocks += 1
                due = start + sent_blocks * self.block_s / speed if speed > 0 else 0.0
                late = self._emit_due([blocks[j] for blocks in per_car], due, speed)
                behind = max(behind, late)
                late_batches += late > self.block_s
        return self._summary(sent_blocks, time.perf_counter() - start,
                             time.process_time() - cpu0, behind, late_batches)

    def _done(self, blocks: int, duration_s: float | None) -> bool:
        return duration_s is not None and blocks * self.block_s >= duration_s - 1e-9

    def _summary(self, blocks: int, wall_s: float, cpu_s: float, behind_s: float,
                 late_batches: int) -> dict:
        cars = {}
        for em in self.cars:
            cars[f"{em.keys.tower}/{em.keys.car}"] = {
                "messages": em.sent, "dropped_by_bridge": em.dropped_by_bridge,
                "commands_accepted": [c.accepted_batches for c in em.commands],
                "drops": em.drops.as_dict()}
        return {"cars_n": len(self.cars), "blocks": blocks, "samples": blocks * self.batch,
                "messages": sum(em.sent for em in self.cars),
                "dropped_by_bridge": sum(em.dropped_by_bridge for em in self.cars),
                "wall_s": wall_s, "cpu_s": cpu_s, "step_batches": self.step_batches,
                "behind_s_max": behind_s, "late_batches": late_batches, "cars": cars}

    def close(self) -> None:
        for em in self.cars:
            em.close()
