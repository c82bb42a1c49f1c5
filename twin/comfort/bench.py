"""Benchmark: one hour of 1 kHz three-axis data through the whole comfort analysis.

Baseline, measured in the same run: ``scipy.signal.sosfilt`` of the same three axes
with the bilinear Wk sections at 1 kHz (what a plain weighting costs), and the ratio.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from scipy import signal


def synthetic_hour(fs_hz: float = 1000.0, duration_s: float = 3600.0, seed: int = 0):
    """Three axes of band-limited vibration; z carries one jerk-limited travel."""
    from twin.comfort.sources import CabinSignals

    rng = np.random.default_rng(seed)
    n = int(fs_hz * duration_s)
    sos = signal.butter(2, [0.5, 60.0], "bandpass", fs=fs_hz, output="sos")
    ax, ay, az = (0.02 * signal.sosfilt(sos, rng.standard_normal(n)) for _ in range(3))
    t = np.arange(n) / fs_hz
    ramp = 1.0  # s of jerk 1 m/s^3 up to 1 m/s^2
    a = np.clip((t - 10) / ramp, 0, 1) - np.clip((t - 12) / ramp, 0, 1)
    a -= np.clip((t - (duration_s - 14)) / ramp, 0, 1) - np.clip((t - (duration_s - 12)) / ramp,
                                                                 0, 1)
    return CabinSignals(ax, ay, az + a, fs_hz, 0.0, "<synthetic hour>", "synthetic")


def run(repeats: int = 5, duration_s: float = 3600.0) -> dict:
    """Median wall time of the analysis and of the sosfilt baseline, in seconds."""
    from twin.comfort.config import load_config
    from twin.comfort.report import analyse
    from twin.comfort.weighting import WK, analog_zpk

    config = load_config()
    data = synthetic_hour(duration_s=duration_s)
    analyse(data, config)  # warm caches (filter design, kernel table)
    times, base = [], []
    z, p, k = analog_zpk(WK)
    sos = signal.zpk2sos(*signal.bilinear_zpk(z, p, k, data.fs_hz))
    for _ in range(repeats):
        t0 = time.perf_counter()
        analyse(data, config)
        times.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        for x in (data.ax, data.ay, data.az):
            signal.sosfilt(sos, x)
        base.append(time.perf_counter() - t0)
    med, bmed = statistics.median(times), statistics.median(base)
    return {"samples_per_axis": data.n, "fs_hz": data.fs_hz, "duration_s": duration_s,
            "repeats": repeats, "median_s": med, "min_s": min(times),
            "baseline_sosfilt_median_s": bmed, "ratio_to_baseline": med / bmed}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="twin bench comfort", description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--duration-s", type=float, default=3600.0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    result = run(args.repeats, args.duration_s)
    if args.json:
        from twin.cli import print_json
        print_json(result)
    else:
        print(f"comfort analysis of {result['duration_s']:g} s at {result['fs_hz']:g} Hz, "
              f"3 axes: median {result['median_s']:.3f} s over {result['repeats']} runs "
              f"(min {result['min_s']:.3f} s)")
        print(f"baseline sosfilt (Wk, bilinear, 3 axes): {result['baseline_sosfilt_median_s']:.3f}"
              f" s; ratio {result['ratio_to_baseline']:.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
