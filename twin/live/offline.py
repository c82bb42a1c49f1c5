"""The twin over a recording, without a bus: the same :class:`~twin.live.car.CarTwin`
the live runner steps, fed the recorded sensor batches in recorded order.

What comes out is what the live twin would have published (predicted cabin IMU and
residual), plus its state after every batch for the 3D view's playback. Plain numpy:
the MCAP reading is :mod:`twin.record.mcap_io`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin.bus import wire
from twin.bus.keys import parse_sensor_key
from twin.errors import InputError
from twin.live.car import CarTwin, TwinOutput
from twin.live.runner import STREAM_OF_KEY
from twin.params import Params


@dataclass
class OfflineRun:
    """Per output batch (``n`` of them) of the twin over a recording, in sensor time."""

    car: str
    t_s: np.ndarray  # (n,) time of each batch's last sample
    frame_x: np.ndarray  # (n, 6) frame q (rad), q' (rad/s)
    sledge_q: np.ndarray  # (n, 6) x, y, z (m), alpha, beta, gamma (rad)
    forces_N: np.ndarray  # (n, 2)
    travel: np.ndarray  # (n, 3) s (m), v (m/s), a (m/s^2)
    residual_rms_mps2: np.ndarray  # (n, 3) cabin IMU residual, RMS over the batch
    outputs: list[TwinOutput]


def recorded_cars(recording) -> list[str]:
    """``tower/car`` of every car with sensor streams in a recording."""
    cars = {f"{p[0].tower}/{p[0].car}" for c in recording.channels.values()
            if (p := parse_sensor_key(c.key)) and p[1] in STREAM_OF_KEY}
    return sorted(cars)


def run_recording(path: str | Path, params: Params, car: str | None = None,
                  max_wait: int = 40) -> OfflineRun:
    """Step the twin over one car's streams of an MCAP recording of this project."""
    from twin.record import mcap_io
    rec = mcap_io.read_recording(path)
    cars = recorded_cars(rec)
    if car is None:
        if len(cars) != 1:
            raise InputError(f"{path}: {len(cars)} cars ({', '.join(cars) or 'none'}); "
                             f"choose one")
        car = cars[0]
    elif car not in cars:
        raise InputError(f"{path}: no sensor streams of car {car!r} "
                         f"(it has {', '.join(cars) or 'none'})")
    twin = None
    outputs: list[TwinOutput] = []
    for msg in rec.messages:
        parsed = parse_sensor_key(msg.key)
        if parsed is None or f"{parsed[0].tower}/{parsed[0].car}" != car:
            continue
        stream = STREAM_OF_KEY.get(parsed[1])
        if stream is None:
            continue
        try:
            batch = msg.batch
        except wire.WireError:
            continue  # the recorder wrote it, so the recorder's drop log had it
        if batch is None or batch.kind.code != wire.STREAM_KIND[stream].code:
            continue
        if twin is None:
            twin = CarTwin(params, batch.dt_ns, max_wait)
        if batch.dt_ns != twin.dt_ns:
            continue
        twin.add(stream, batch.t0_ns, batch.data)
        if (out := twin.process()) is not None:
            outputs.append(out)
    if not outputs:
        raise InputError(f"{path}: car {car} has too little aligned data for the twin")
    return _collect(car, outputs)


def _collect(car: str, outputs: list[TwinOutput]) -> OfflineRun:
    t = np.array([o.t_end_ns * 1e-9 for o in outputs])
    rms = np.array([np.sqrt(np.mean(o.residual[:, :3] ** 2, axis=0)) for o in outputs])
    return OfflineRun(car, t, np.array([o.x_end for o in outputs]),
                      np.array([o.sledge_q_end for o in outputs]),
                      np.array([o.forces_end_N for o in outputs]),
                      np.array([o.travel_end for o in outputs]), rms, outputs)
