"""``twin bench soak``: the real bench for half a minute (an emulator playing 5 cars at
1 kHz, ``twin serve`` following them, a WebSocket client of ``/api/stream`` per car and
the dashboard in headless Chromium), and its loss counting on made-up counters."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from browser_helpers import REPO, chromium_available

from twin.server import soak_bench
from twin.server.bench import TOWER

pytestmark = [pytest.mark.integration, pytest.mark.browser, pytest.mark.slow]

MINUTES = 0.5
CARS = 5


@pytest.fixture(scope="module")
def soak() -> dict:
    args = [sys.executable, "-m", "twin.cli", "bench", "soak", "--minutes", str(MINUTES),
            "--cars", str(CARS), "--warmup", "10", "--sample", "2", "--json"]
    if chromium_available() is not None:
        args.append("--no-browser")
    proc = subprocess.run(args, cwd=REPO, capture_output=True, text=True, timeout=180)
    assert proc.returncode in (0, 1), proc.stderr[-3000:]  # 1: grows (rings still filling)
    return json.loads(proc.stdout)


def test_soak_figures(soak):
    for who in ("server", "emulator"):
        p = soak["processes"][who]
        assert p["samples_after_warmup"] >= 3
        for key in ("start", "warmup_end", "end", "slope_per_10min"):
            assert p["rss_mib"][key] is not None and p["fds"][key] is not None
        assert 10 < p["rss_mib"]["end"] < 4000
        assert 3 < p["fds"]["end"] < 1000
    assert soak["verdict"] in ("flat", "grows")
    assert soak["verdicts"]["server"] == soak["verdict"] or soak["verdict"] == "grows"
    assert len(soak["series"]["t_s"]) == len(soak["series"]["server_rss_mib"]) >= 10
    assert soak["server_errors"]["tracebacks"] == 0


def test_soak_delivers_every_sample(soak):
    """Every car's stream covers the soak at 1 kHz, and nothing is lost anywhere: not on
    the bus, not in the twin, not on the way to the browser."""
    assert sorted(soak["cars"]) == [f"{TOWER}/car{i}" for i in range(1, CARS + 1)]
    least = 0.9 * MINUTES * 60 * 1000  # a stream starts with 2 s of history
    for car, c in soak["cars"].items():
        assert c["lost"] == 0, (car, c)
        assert c["stream"]["samples"] >= least, (car, c["stream"])
        assert c["stream"]["holes"] == c["stream"]["dropped"] == 0
        assert c["not_processed"] == c["twin_lookahead"], c
        assert c["twin"]["missing_batches"] == c["twin"]["dropped_batches"] == 0
    assert soak["lost"] == 0
    assert soak["delivered"] >= least * CARS
    if soak["setup"]["browser"]:
        d = soak["dashboard"]
        assert d["stream"]["samples"] >= 0.5 * least, d
        assert d["stream"]["holes"] == 0 and d["console_errors"] == [], d


def test_losses_are_counted():
    """A hole between two stream messages, the server's dropped counter, a sequence gap
    and a bridged sample each count as lost; a stream that ended too."""
    st = soak_bench.StreamCount("rottweil/car1")
    st.take({"t_s": [0.0, 0.02], "decimation": 20, "dropped": 0})
    st.take({"t_s": [0.04, 0.06], "decimation": 20, "dropped": 0})
    assert (st.samples, st.lost) == (80, 0)
    st.take({"t_s": [0.12], "decimation": 20, "dropped": 0})  # 0.08 and 0.10 missing
    assert st.holes == 40 and st.lost == 40
    st.take({"t_s": [0.14], "decimation": 20, "dropped": 7})
    assert st.lost == 47
    st.error = "the stream ended"
    assert st.lost == 48
    entry = {"car": "rottweil/car1", "status": "running", "health": {
        "samples": 100, "missing_batches": {"k1": 2}, "drops": {"k1": {"queue full": 3}},
        "bridged_samples": {"cabin": 5}, "late_batches": 0, "resets": 0, "failures": 0,
        "restarts": 0, "lag_s": 0.003}}
    c = soak_bench.car_counters(entry)
    assert c["drops_by_reason"] == {"queue full": 3}
    assert soak_bench.twin_lost(c) == 2 + 3 + 5


def test_slope_and_verdict():
    t = [0.0, 300.0, 600.0, 900.0]
    assert soak_bench.slope(t, [100.0, 101.0, 102.0, 103.0]) == pytest.approx(2.0)
    assert soak_bench.slope(t[:2], [1.0, 2.0]) is None
    settings = {"rss_slope_max_mib_per_10min": 1.0, "fd_slope_max_per_10min": 0.5}
    samples = [{"t_s": ti, "server": {"rss_mib": 100.0 + k * 0.1, "fds": 40, "threads": 9,
                                      "cpu_s": ti}} for k, ti in enumerate(t)]
    flat = soak_bench.process_figures(samples, "server", 0.0)
    assert soak_bench.verdict(flat, settings) == "flat"
    samples[-1]["server"]["fds"] = 45
    assert soak_bench.verdict(soak_bench.process_figures(samples, "server", 0.0),
                              settings) == "grows"
