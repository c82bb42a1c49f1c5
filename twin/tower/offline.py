"""A scenario written straight to a file, without the bus (tests and offline work)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twin.interchange import write_csv
from twin.tower.emulator import Emulator
from twin.tower.scenario import Scenario

IMU_NAMES = ("ax", "ay", "az", "gx", "gy", "gz")


def scenario_columns(scenario: Scenario, duration_s: float, params=None) -> dict:
    """Run the emulator's plant for ``duration_s`` and return interchange columns; time
    is the sensor clock, in seconds from the first sample."""
    em = Emulator(scenario, params=params)
    blocks = [em.step_block() for _ in range(int(round(duration_s * em.plant.fs_hz
                                                       / em.batch)))]
    dt = blocks[0].dt_ns
    n = sum(len(b.cabin) for b in blocks)
    cols = {"t": np.arange(n) * dt * 1e-9}
    travel = np.vstack([b.travel for b in blocks])
    act = np.vstack([b.actuator for b in blocks])
    cols.update({"s": travel[:, 0], "v": travel[:, 1], "a": travel[:, 2],
                 "f1": act[:, 0, 0], "f2": act[:, 1, 0], "i1": act[:, 0, 1],
                 "i2": act[:, 1, 1]})
    for where in ("cabin", "sledge"):
        data = np.vstack([getattr(b, where) for b in blocks])
        for k, c in enumerate(IMU_NAMES):
            cols[f"{where}_{c}"] = data[:, k]
    return cols


def write_scenario_csv(scenario: Scenario, duration_s: float, path: str | Path,
                       params=None) -> Path:
    return write_csv(path, scenario_columns(scenario, duration_s, params))


def write_scenario_mcap(scenario: Scenario, duration_s: float, path: str | Path,
                        params=None, tower: str | None = None, car: str | None = None
                        ) -> Path:
    """Run the emulator's plant for ``duration_s`` and write its sensor streams as the
    recorder would have written them from the bus: one wire batch per stream and
    bridge batch (or one car frame, with the scenario's ``[bridge] layout = "frames"``),
    stamped on the sensor clock (no jitter, no dropouts: no bus)."""
    from twin.record.mcap_io import RecordingWriter
    from twin.tower.emulator import block_batches, layout_keys
    em = Emulator(scenario, params=params, tower=tower, car=car)
    keys = layout_keys(em.keys, em.layout)
    writer = RecordingWriter(path, info={"recorder": "twin.tower.offline",
                                         "scenario": scenario.name})
    try:
        for seq in range(int(round(duration_s * em.plant.fs_hz / em.batch))):
            block = em.step_block()
            publish_ns = block.t0_ns + block.dt_ns * (len(block.cabin) - 1)
            for name, batch in block_batches(block, em.layout, seq, publish_ns).items():
                writer.add(keys[name], batch, now_s=0.0)
    finally:
        writer.close()
    return Path(path)
