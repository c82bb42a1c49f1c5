"""Benchmark: a full 59-step record for both actuators at 1 kHz, estimated and fitted.

Baseline, measured in the same run on the same data: the plain FFT estimate of each
measurement window (``numpy.fft.rfft`` of force and IMU axes, ratio at the step's bin),
which is what the orthogonal correlation replaces.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np


def _record(cfg, params):
    from twin.ident import synth
    from twin.ident.plan import plan_for_model
    from twin.model.car import CarModel
    from twin.model.linear import linearize

    plan = plan_for_model(cfg["plan"], linearize(CarModel(params)), cfg["detect"]["settle_s"])
    cols = synth.simulate(plan, params, (1, 2), cfg["plan"]["fs_hz"],
                          cfg["synth"]["oversample"])
    return synth.add_noise(cols, cfg["noise"]["imu_rms_mps2"], cfg["noise"]["force_rms_N"], 0)


def _fft_baseline(data, windows):
    for w in windows:
        u = data.f1 if w.actuator == 1 else data.f2
        U = np.fft.rfft(u[w.start:w.stop])
        Y = np.fft.rfft(data.Y[w.start:w.stop], axis=0)
        k = w.n_periods  # the step's bin: a whole number of periods in the window
        _ = Y[k] / U[k]


def run(repeats: int = 5) -> dict:
    """Median wall times (s) of estimation, fit and the FFT baseline."""
    from twin import params as params_mod
    from twin.ident.config import load_config
    from twin.ident.correlation import estimate, find_windows
    from twin.ident.fit import ResponseModel, fit
    from twin.ident.records import from_columns

    cfg = load_config()
    params = params_mod.load()
    t0 = time.perf_counter()
    data = from_columns(_record(cfg, params), "<synthetic>")
    sim_s = time.perf_counter() - t0
    c = np.array(params["bearing.c_Nm_per_rad"]) * [1.2, 0.8, 1.15]
    d = np.array(params["bearing.d_Nms_per_rad"]) * [0.8, 1.25, 1.1]
    start = params.replace(**{"bearing.c_Nm_per_rad": c.tolist(),
                              "bearing.d_Nms_per_rad": d.tolist()})
    t0 = time.perf_counter()
    model = ResponseModel(start)
    linearize_s = time.perf_counter() - t0
    from twin.ident.settle import target_settle_s
    settle = target_settle_s(start, cfg["plan"])  # detect.settle_s "auto": once per start
    est, fits, base, det = [], [], [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        resp = estimate(data.f1, data.f2, data.Y, data.fs_hz, cfg["detect"],
                        settle_target_s=settle)
        est.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        windows = find_windows(data.f1, data.f2, data.fs_hz, cfg["detect"],
                               settle_target_s=settle)
        det.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        _fft_baseline(data, windows)
        base.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        fit(resp, start, cfg["fit"], model=model, verify=False)
        fits.append(time.perf_counter() - t0)
    return {"samples": len(data.f1), "fs_hz": data.fs_hz, "steps": int(sum(len(r.f_hz)
                                                                          for r in resp)),
            "repeats": repeats, "simulation_s": sim_s,
            "estimate_median_s": statistics.median(est),
            "detect_median_s": statistics.median(det),
            "baseline_fft_median_s": statistics.median(base),
            "fit_median_s": statistics.median(fits), "linearize_s": linearize_s,
            "targets_s": {"estimate": 0.1, "fit": 2.0}}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="twin bench ident", description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    r = run(args.repeats)
    if args.json:
        from twin.cli import print_json
        print_json(r)
    else:
        print(f"ident: {r['samples']} samples at {r['fs_hz']:g} Hz, {r['steps']} steps "
              f"(both actuators), median of {r['repeats']}")
        print(f"  response estimate {r['estimate_median_s']:.4f} s (target < 0.1 s; of which "
              f"step detection {r['detect_median_s']:.4f} s); baseline FFT of the same "
              f"windows {r['baseline_fft_median_s']:.4f} s")
        print(f"  fit {r['fit_median_s']:.4f} s (target < 2 s) after one linearization "
              f"{r['linearize_s']:.3f} s; simulating the record took {r['simulation_s']:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
