"""``twin bench plant``: the tower emulator's plants, native and MuJoCo, side by side.

One car of the demo scenario at its 1 kHz sensor rate, stepped as the emulator steps it
(blocks of ``batch_samples`` through :meth:`Emulator.step_block`, with the scenario's
excitation, rides, rails, drives and sensors), no bus. The figure is sensor seconds per
wall second (the ratio to real time), the median of several runs; building the plant
(and the MuJoCo plant's equilibrium) and one warm-up block are outside the timing.
"""

from __future__ import annotations

import argparse

import numpy as np

from twin.sim.bench import _median_rate, machine

PLANTS = ("native", "mujoco")


def run(seconds: float = 10.0, repeats: int = 5, scenario_name: str = "demo") -> dict:
    from twin import params as params_mod
    from twin.tower.emulator import Emulator
    from twin.tower.scenario import load_scenario
    params = params_mod.load()
    out = {"scenario": scenario_name, "seconds": seconds, "repeats": repeats,
           "machine": machine(), "realtime_factor": {}}
    for plant in PLANTS:
        scenario = load_scenario(scenario_name)
        scenario.values["plant"]["model"] = plant
        rates = []
        for _ in range(repeats):
            em = Emulator(scenario, params=params)  # a fresh car each run
            em.step_block()  # warm-up (numba, the first forward)
            blocks = int(round(seconds * em.plant.fs_hz / em.batch))
            out["fs_hz"] = em.plant.fs_hz

            def steps(em=em, blocks=blocks):
                for _ in range(blocks):
                    em.step_block()
            rates.append(_median_rate(steps, seconds, 1))
        out["realtime_factor"][plant] = float(np.median(rates))
    rf = out["realtime_factor"]
    out["native_over_mujoco"] = rf["native"] / rf["mujoco"]
    return out


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, default=10.0, help="sensor seconds per run")
    p.add_argument("--repeats", type=int, default=5, help="runs per figure (median)")
    p.add_argument("--scenario", default="demo", help="scenario (default demo)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def report(args: argparse.Namespace) -> int:
    res = run(args.seconds, args.repeats, args.scenario)
    if args.json:
        from twin.cli import print_json
        print_json(res)
        return 0
    m = res["machine"]
    print(f"tower emulator plant, one car of {res['scenario']} at {res['fs_hz']:g} Hz, "
          f"median of {res['repeats']} runs of {res['seconds']:g} s ({m['cpu']}, "
          f"python {m['python']})")
    for k, v in res["realtime_factor"].items():
        print(f"  {k:<8} {v:8.1f} x real time (sensor s per wall s)")
    print(f"  native / mujoco: {res['native_over_mujoco']:.1f}")
    return 0
