"""``twin bench live`` at a tiny size: it runs and prints the figures side by side (raw
zenoh latency idle and beside the twin, twin sample-to-residual latency, cars per core).
Speeds are not asserted (a shared machine); only that the figures exist and are sane."""

import json
import math
import subprocess
import sys

import pytest
from path_helpers import ENV, ROOT

pytestmark = pytest.mark.integration


def test_bench_live_tiny_prints_side_by_side():
    r = subprocess.run([sys.executable, "-m", "twin.cli", "bench", "live", "--bus-seconds",
                        "1.5", "--sim-seconds", "1"], cwd=ROOT, env=ENV, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    out = r.stdout
    print("\n" + out)
    for line in ("raw zenoh", "twin sample-to-residual", "raw two hops, same run",
                 "the twin adds", "cars per core"):
        assert line in out


def test_bench_live_measures_the_relay_beside_the_twin():
    """The raw two hops come from the same run: the relay puts again every block the twin
    steps (all five streams' echoes in), and the addition is the difference of p99s."""
    from twin.live import bench
    tw = bench.twin_latency(2.0)
    # 3 s of emulated blocks at 100 a second, less the first half second: ~250 each
    assert tw["n"] > 150 and abs(tw["raw_two_hops_n"] - tw["n"]) <= 0.1 * tw["n"], tw
    assert 0 < tw["raw_two_hops_median_ms"] < 1000 and 0 < tw["median_ms"] < 1000
    assert tw["twin_addition_p99_ms"] == round(tw["p99_ms"] - tw["raw_two_hops_p99_ms"], 3)
    assert tw["bridged_samples"] == 0


def test_bench_live_run_figures():
    from twin.live import bench
    cap = bench.cars_per_core(0.5)
    assert cap["cars_per_core"] > 0 and math.isfinite(cap["cars_per_core_with_wire"])
    assert math.isfinite(cap["cars_per_core_frames"]) and cap["cars_per_core_frames"] > 0
    raw = bench.raw_zenoh_latency(0.5)
    assert raw["received"] == raw["sent"] == 500 and 0 < raw["median_ms"] < 1000


def test_bench_fleet_tiny_measures_the_router_a_worker_and_a_recorder():
    """``twin bench fleet`` at a tiny size: every message through the router arrives,
    in both sensor layouts the worker follows every car and the recorder keeps every
    message, and the estimate follows from the measured figures."""
    r = subprocess.run([sys.executable, "-m", "twin.cli", "bench", "fleet", "--seconds", "1",
                        "--keys", "5", "--cars", "2", "--frame-cars", "3", "--json"],
                       cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    routed = out["through_router"]
    assert 0.99 * routed["sent"] <= routed["received"] <= routed["sent"]  # blocking puts
    assert routed["router_cpu_us_per_msg"] > 0
    assert list(out["layouts"]) == ["streams", "frames"]
    for layout, per_block in (("streams", 5), ("frames", 1)):
        worker, rec, fleet = (out["layouts"][layout][k] for k in ("worker", "recorder",
                                                                  "fleet"))
        assert worker["layout"] == rec["layout"] == fleet["layout"] == layout
        assert worker["cars_followed"] == worker["cars"] == (3 if layout == "frames" else 2)
        assert worker["cars_per_core_end_to_end"] > 0
        assert fleet["worker_cores"] == math.ceil(1000 / worker["cars_per_core_end_to_end"])
        # 2 cars' sensor messages for at least the 1 s window, all kept
        assert rec["dropped"] == 0, rec
        assert rec["messages_recorded"] >= 2 * per_block * 100 * 1, rec
        assert rec["recorder_cpu_us_per_msg"] > 0
        core = out["layouts"][layout]["core"]  # the twin alone, quiet and under the load
        assert core["cars"] == worker["cars"] and core["layout"] == layout
        assert core["quiet_cpu_us_per_block"] > 0 and core["loaded_cpu_us_per_block"] > 0
        # the bus side without a twin took the feeder's traffic while the core ran
        assert core["bus_side_batches_taken"] >= core["cars"] * per_block * 100, core
    view = out["view"]  # the server as a view of the frame cars' outputs, every one shown
    assert view["cars"] == view["cars_shown"] == 3 and view["view_cpu_ms_per_car_s"] > 0
    both = out["layouts"]["frames"]["worker_and_view"]
    assert both["cars_per_core"] < out["layouts"]["frames"]["worker"][
        "cars_per_core_end_to_end"]


def test_bench_fleet_refuses_bad_sizes():
    r = subprocess.run([sys.executable, "-m", "twin.cli", "bench", "fleet", "--cars", "0"],
                       cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "--cars must be at least 1" in r.stderr, r.stderr
