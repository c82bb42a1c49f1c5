"""``twin gap FILE``: the sim-to-real gap diagnosis of a recording; ``twin gap benchmark``:
its blind check on emulator recordings with hidden effects."""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

from twin.errors import InputError
from twin.jsonsafe import json_safe

BENCHMARK = "benchmark"


def register(subparsers) -> None:
    """Add the ``gap`` command."""
    p = subparsers.add_parser(
        "gap", help="diagnose the gap between twin and tower in a recording",
        description="Run the twin on a recording's measured inputs, locate the residual "
                    "(axis, band, experiment, step, operating condition), rank the "
                    "candidate unmodelled effects on held-out experiments and report how "
                    "far the gap shrinks. 'twin gap benchmark' runs the blind check.")
    p.add_argument("file", metavar="FILE|benchmark",
                   help="recording (this project's MCAP or CSV interchange), or "
                        "'benchmark' for the blind check")
    p.add_argument("--car", help="TOWER/CAR of a recording with several cars")
    p.add_argument("--params", help="the twin's parameter set (default config's)")
    p.add_argument("--settings", help="gap settings TOML (default config/gap.toml)")
    p.add_argument("--size", default="ci", help="benchmark: size from "
                   "config/gap_benchmark.toml [sizes] (ci or full)")
    p.add_argument("--out", help="benchmark: directory for recordings, labels, diagnoses "
                   "(default: a temporary one); diagnosis: also write the JSON here")
    p.add_argument("--jobs", type=int, help="benchmark: worker processes (default: cores)")
    p.add_argument("--seed", type=int, help="benchmark: seed of the cases")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from twin.cli import print_json
    if args.file == BENCHMARK and not Path(BENCHMARK).exists():
        return run_benchmark(args)
    from twin import params as params_mod
    from twin.gap import diagnose, read_gap_data
    from twin.gap.settings import load_settings
    settings = load_settings(args.settings)
    data = read_gap_data(args.file, args.car)
    result = json_safe(diagnose(data, params_mod.load(args.params), settings).to_dict())
    if args.out:
        import json
        Path(args.out).write_text(json.dumps(result, indent=1))
    if args.json:
        print_json(result)
    else:
        print(format_report(result))
    return 0


def run_benchmark(args: argparse.Namespace) -> int:
    from twin.cli import print_json
    from twin.gap.benchmark import run_benchmark as bench

    def log(msg):
        print(msg, file=sys.stderr if args.json else sys.stdout, flush=True)

    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs {args.jobs}: must be >= 1")
    if args.out:
        summary = bench(args.size, args.out, args.jobs, args.seed, log=log)
    else:
        with tempfile.TemporaryDirectory(prefix="twin-gap-bench-") as tmp:
            summary = bench(args.size, tmp, args.jobs, args.seed, log=log)
    summary = json_safe(summary)
    if args.json:
        print_json(summary)
    else:
        print(format_benchmark(summary))
    return 0


def format_report(r: dict) -> str:
    lines = [f"{r['source']}: {r['duration_s']:.1f} s at {r['fs_hz']:.0f} Hz",
             f"verdict: {r['verdict']}", f"  {r['description']}",
             f"gap (noise-weighted NRMSE): {r['gap']['before']:.4f} -> {r['gap']['after']:.4f}"
             f"  (noise floor {r['noise_floor']:.4f})"]
    filled = r.get("filled") or {}
    if filled.get("gaps"):
        lines.append(f"filled {filled['gaps']} gap(s) of {filled['samples']} lost sample(s) "
                     f"by interpolation; {filled['left_out_s']:.1f} s after them not scored")
    lines.append("where:")
    for w in r["where"]:
        lines.append(f"  {w['axis']:3s} {w['f_lo_hz']:7.2f}-{w['f_hi_hz']:7.2f} Hz  "
                     f"{100 * w['share']:5.1f} %")
    lines.append("ranking (held out):")
    for k in r["ranking"]:
        lines.append(f"  {k['effect']:24s} shrink {100 * k['shrink']:6.1f} %  "
                     f"excess {k['excess_before']:.3g} -> {k['excess_after']:.3g}"
                     + ("" if k["held_out"] else "  (screened out)"))
    a = r["gap"].get("a95_measured_m_s2")
    if a:
        t, f = r["gap"]["a95_twin_m_s2"], r["gap"]["a95_after_m_s2"]
        lines.append("A95 (m/s^2) measured / twin / twin+effect: "
                     + ", ".join(f"{ax} {a[ax]:.3f}/{t[ax]:.3f}/{f[ax]:.3f}" for ax in "xyz"))
    lines.append(f"({r['elapsed_s']:.1f} s)")
    return "\n".join(lines)


def format_benchmark(s: dict) -> str:
    def pct(v):
        return "n/a" if v is None else f"{100 * v:.1f} %"

    lines = [f"gap benchmark '{s['size']}': {s['cases']} recordings of {s['duration_s']:.0f} s",
             f"top-1 accuracy: {pct(s['top1_accuracy'])} (single effects "
             f"{pct(s['top1_accuracy_single'])})",
             f"'none' claimed with an effect present: {s['none_claimed_when_present']}",
             f"fitted parameters within 10 %: {pct(s['params_within_10pct'])} "
             f"(median error {pct(s['param_error_median'])}, max {pct(s['param_error_max'])})",
             f"median held-out shrink where an effect was present: "
             f"{pct(s['median_shrink_present'])}",
             f"diagnosis wall time, median: {s['diagnosis_wall_s_median']:.1f} s "
             f"({s['jobs']} jobs)", "confusion (truth -> verdicts):"]
    for truth, got in sorted(s["confusion"].items()):
        lines.append(f"  {truth:45s} " + ", ".join(f"{k}: {v}" for k, v in sorted(got.items())))
    return "\n".join(lines)
