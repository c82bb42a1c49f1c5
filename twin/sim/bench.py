"""Benchmark of the nonlinear 3-DOF twin at 1 kHz on one core.

Prints simulated seconds per wall second for the ways the twin is stepped (RK4: one
sample per call, blocks of 10 samples as the bus delivers them, one long block; the
exponential integrator of :mod:`twin.sim.exponential` in blocks), the accuracy each
reaches against a tight adaptive reference, and the adaptive reference's own speed as
the baseline measured in the same run.
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np

from twin.model.car import CarModel
from twin.sim.batch import simulate_adaptive
from twin.sim.exponential import ExponentialStepper
from twin.sim.stepper import Stepper


def machine() -> dict:
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    import numba
    return {"cpu": cpu, "cores": os.cpu_count(), "python": platform.python_version(),
            "numpy": np.__version__, "numba": numba.__version__}


def bench_inputs(model: CarModel, seconds: float, fs_hz: float):
    """A 400 N sine at 9.5 Hz on f1 and a smooth sledge sway of 0.1 mm at 3 Hz."""
    t = np.arange(int(round(seconds * fs_hz)) + 1) / fs_hz
    w = 2 * np.pi * 3.0
    q = np.zeros((len(t), 6))
    qd, qdd = np.zeros_like(q), np.zeros_like(q)
    q[:, 1], qd[:, 1], qdd[:, 1] = 1e-4 * np.sin(w * t), 1e-4 * w * np.cos(w * t), \
        -1e-4 * w * w * np.sin(w * t)
    f = np.column_stack([400 * np.sin(2 * np.pi * 9.5 * t), np.zeros_like(t)])
    return t, model.input_sequence(len(t), f_N=f, sledge_q=q, sledge_qd=qd, sledge_qdd=qdd)


def _median_rate(fn, sim_s: float, repeats: int) -> float:
    walls = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        walls.append(time.perf_counter() - start)
    return sim_s / float(np.median(walls))


def run(seconds: float = 20.0, repeats: int = 5, fs_hz: float = 1000.0,
        reference_s: float = 2.0) -> dict:
    model = CarModel(variant="twin")
    t, U = bench_inputs(model, seconds, fs_hz)
    dt = 1.0 / fs_hz
    x0 = model.equilibrium(U[0])
    Stepper(model, dt, x0=x0, u0=U[0]).run(U[1:11])  # compile (or load the cache) first

    def block(size, kind=Stepper):
        st0 = kind(model, dt, x0=x0, u0=U[0])
        start = st0.save()

        def go():
            st0.restore(start)
            for k in range(1, len(U), size):
                st0.run(U[k:k + size])
        return go

    def per_sample():
        st = Stepper(model, dt, x0=x0, u0=U[0])
        n = min(len(U), int(2 * fs_hz) + 1)  # per-sample calls are slow: 2 s is enough
        for k in range(1, n):
            st.step(U[k])

    ExponentialStepper(model, dt, x0=x0, u0=U[0]).run(U[1:11])
    rates = {
        "rk4_block_10_samples": _median_rate(block(10), seconds, repeats),
        "rk4_one_block": _median_rate(block(len(U)), seconds, repeats),
        "rk4_per_sample_step": _median_rate(per_sample, min(seconds, 2.0), repeats),
        "exponential_block_10_samples": _median_rate(block(10, ExponentialStepper), seconds,
                                                     repeats),
        "exponential_one_block": _median_rate(block(len(U), ExponentialStepper), seconds,
                                              repeats),
    }
    nref = int(round(reference_s * fs_hz)) + 1
    start = time.perf_counter()
    _, Yref = simulate_adaptive(model, t[:nref], U[:nref], x0)
    ref_wall = time.perf_counter() - start
    errors = {name: _rel_error(kind(model, dt, x0=x0, u0=U[0]).run(U[1:nref]), Yref)
              for name, kind in (("rk4", Stepper), ("exponential", ExponentialStepper))}
    baseline = reference_s / ref_wall
    return {
        "model": "3-DOF nonlinear twin at fs_hz: RK4, and the exponential integrator",
        "fs_hz": fs_hz, "seconds": seconds, "repeats": repeats, "realtime_factor": rates,
        "baseline_adaptive_dop853_realtime_factor": baseline,
        "speedup_vs_baseline_exponential_block_10":
            rates["exponential_block_10_samples"] / baseline,
        "accuracy_p0_rel_max_error_vs_adaptive": errors,
        "machine": machine(),
    }


def _rel_error(Y: np.ndarray, Yref: np.ndarray) -> float:
    """Max |error| of the P0 acceleration over its max |value|."""
    return float(np.max(np.abs(Y[:, 0:3] - Yref[:, 0:3])) / np.max(np.abs(Yref[:, 0:3])))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="twin bench model", description=__doc__)
    add_arguments(p)
    return report(p.parse_args(argv))


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--seconds", type=float, default=20.0, help="simulated seconds per run")
    p.add_argument("--repeats", type=int, default=5, help="runs per figure (median)")
    p.add_argument("--json", action="store_true", help="print one JSON object")


def report(args: argparse.Namespace) -> int:
    res = run(args.seconds, args.repeats)
    if args.json:
        from twin.cli import print_json
        print_json(res)
        return 0
    m = res["machine"]
    print(f"3-DOF nonlinear twin at {res['fs_hz']:g} Hz, one core ({m['cpu']}, "
          f"python {m['python']}, numba {m['numba']})")
    for k, v in res["realtime_factor"].items():
        print(f"  {k:<30} {v:8.0f} x real time")
    base = res["baseline_adaptive_dop853_realtime_factor"]
    print(f"  baseline (scipy DOP853, rtol 1e-10): {base:.1f} x real time; exponential in "
          f"blocks of 10 is {res['speedup_vs_baseline_exponential_block_10']:.0f} x faster")
    for k, v in res["accuracy_p0_rel_max_error_vs_adaptive"].items():
        print(f"  accuracy ({k}): P0 acceleration max rel. error vs adaptive {v:.2e}")
    return 0
