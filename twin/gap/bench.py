"""Benchmark: the gap diagnosis of a fifteen-minute 1 kHz recording on one core.

The recording is the ``gap_long`` scenario (the benchmark's experiments repeated, a
cabin mode on) written as MCAP. The measuring process is started pinned to one CPU,
so every thread it ever makes (BLAS, numba) shares that core. Baseline, measured in
the same run: one pass of the twin over the same recording (``twin.gap.replay``),
what the live twin does with it; the diagnosis is reported as a multiple of it.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path


def _timed(fn, repeats: int):
    walls, cpus, out = [], [], None
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        walls.append(time.perf_counter() - w0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus), out


def run(repeats: int = 3, duration_s: float = 900.0) -> dict:
    from twin import params as params_mod
    from twin.gap import diagnose, read_gap_data
    from twin.gap.replay import replay
    from twin.tower.offline import write_scenario_mcap
    from twin.tower.scenario import load_scenario

    params = params_mod.load()
    with tempfile.TemporaryDirectory(prefix="twin-gap-bench-") as tmp:
        path = Path(tmp) / "gap_long.mcap"
        t0 = time.perf_counter()
        write_scenario_mcap(load_scenario("gap_long"), duration_s, path)
        generate_s = time.perf_counter() - t0
        read_s, _, data = _timed(lambda: read_gap_data(path), 1)
        diagnose(data.slice(0, min(len(data), 20000)), params)  # compile and warm caches
        base_s, base_cpu, _ = _timed(lambda: replay(data, params), repeats)
        diag_s, diag_cpu, result = _timed(lambda: diagnose(data, params).to_dict(), repeats)
    return {"duration_s": duration_s, "samples": len(data), "repeats": repeats,
            "cpus": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None,
            "generate_s": generate_s, "read_mcap_s": read_s,
            "twin_replay_s": base_s, "twin_replay_cpu_s": base_cpu,
            "diagnosis_s": diag_s, "diagnosis_cpu_s": diag_cpu,
            "diagnosis_over_replay": diag_s / base_s,
            "verdict": result["verdict"], "found_params": result["found_params"]}


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--duration-s", type=float, default=900.0)
    p.add_argument("--json", action="store_true")


def run_on_one_core(repeats: int, duration_s: float) -> dict:
    """:func:`run` in a child process pinned to one CPU from its start."""
    import json
    import subprocess
    import sys
    cpu = min(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    pin = (lambda: os.sched_setaffinity(0, {cpu})) if cpu is not None else None
    out = subprocess.run([sys.executable, "-m", "twin.gap.bench", str(repeats),
                          str(duration_s)], capture_output=True, text=True, check=True,
                         preexec_fn=pin, stdin=subprocess.DEVNULL)
    return json.loads(out.stdout.strip().splitlines()[-1])


def report(args: argparse.Namespace) -> int:
    from twin.cli import print_json
    from twin.jsonsafe import json_safe
    r = run_on_one_core(args.repeats, args.duration_s)
    if args.json:
        print_json(json_safe(r))
        return 0
    print(f"gap diagnosis of {r['duration_s']:.0f} s at 1 kHz ({r['samples']} samples), "
          f"on {r['cpus']} core, median of {r['repeats']}:")
    print(f"  read MCAP        {r['read_mcap_s']:7.2f} s")
    print(f"  twin replay      {r['twin_replay_s']:7.2f} s   (baseline)")
    print(f"  diagnosis        {r['diagnosis_s']:7.2f} s   ({r['diagnosis_cpu_s']:.2f} CPU-s, "
          f"{r['diagnosis_over_replay']:.1f} x the replay)")
    print(f"  verdict          {r['verdict']}")
    return 0


if __name__ == "__main__":
    import json
    import sys

    from twin.jsonsafe import json_safe
    print(json.dumps(json_safe(run(int(sys.argv[1]), float(sys.argv[2])))))
