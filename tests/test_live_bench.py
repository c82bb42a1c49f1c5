"""``twin bench live`` at a tiny size: it runs and prints the three figures side by side
(raw zenoh latency, twin sample-to-residual latency, cars per core). Speeds are not
asserted (a shared machine); only that the figures exist and are sane."""

import math
import subprocess
import sys

from test_path_helpers import ENV, ROOT


def test_bench_live_tiny_prints_side_by_side():
    r = subprocess.run([sys.executable, "-m", "twin.cli", "bench", "live", "--bus-seconds",
                        "1.5", "--sim-seconds", "1"], cwd=ROOT, env=ENV, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    print("\n" + out)
    for line in ("raw zenoh", "twin sample-to-residual", "cars per core"):
        assert line in out


def test_bench_live_run_figures():
    from twin.live import bench
    cap = bench.cars_per_core(0.5)
    assert cap["cars_per_core"] > 0 and math.isfinite(cap["cars_per_core_with_wire"])
    raw = bench.raw_zenoh_latency(0.5)
    assert raw["received"] == raw["sent"] == 500 and 0 < raw["median_ms"] < 1000
