"""``twin gap FILE``: the sim-to-real gap diagnosis of a recording; ``twin gap benchmark``:
its blind check on emulator recordings with hidden effects."""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from twin.commands.common import help_text, load_params
from twin.errors import InputError
from twin.jsonsafe import json_safe

BENCHMARK = "benchmark"


def register(subparsers) -> None:
    """Add the ``gap`` command."""
    p = subparsers.add_parser(
        "gap", help="diagnose the gap between twin and tower in a recording",
        **help_text("Run the twin on a recording's measured inputs, locate the residual "
                    "(axis, band, experiment, step, operating condition), rank the "
                    "candidate unmodelled effects on held-out experiments and report how "
                    "far the gap shrinks. 'twin gap benchmark' runs the blind check on "
                    "emulator recordings with hidden effects (progress: k of N, elapsed, "
                    "left, on stderr).",
                    "twin emulate --scenario fig6_cabin_mode --to-file /tmp/cabin.csv "
                    "--duration 20",
                    "twin gap /tmp/cabin.csv",
                    "twin gap benchmark --size ci --jobs 2 --out /tmp/gap-bench"))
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
    p.add_argument("--config", help="benchmark: its settings TOML (default "
                   "config/gap_benchmark.toml)")
    p.add_argument("--plant", choices=("mujoco", "native"), help="benchmark: the emulator's "
                   "plant for the recordings (default config/gap_benchmark.toml's: mujoco, "
                   "which shares no code with the twin's equations)")
    p.add_argument("--reuse", action="store_true", help="benchmark: diagnose again the "
                   "recordings of an earlier run in --out whose cases are drawn as now; "
                   "make only the others")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from twin.cli import print_json
    if args.file == BENCHMARK and not Path(BENCHMARK).exists():
        return run_benchmark(args)
    from twin.gap import diagnose, read_gap_data
    from twin.gap.settings import load_settings
    from twin.progress import Progress
    settings = load_settings(args.settings)
    data = read_gap_data(args.file, args.car)
    with Progress(f"twin gap {args.file}"):  # a status line while a long one runs
        result = json_safe(diagnose(data, load_params(args), settings).to_dict())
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
    from twin.gap.accuracy import run_benchmark as bench
    from twin.progress import Progress

    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs {args.jobs}: must be >= 1")
    if args.reuse and not args.out:
        raise InputError("--reuse needs --out, the folder of the earlier run")

    def go(out):
        with Progress("twin gap benchmark") as progress:
            return bench(args.size, out, args.jobs, args.seed, args.config,
                         log=progress.log, plant=args.plant, reuse=args.reuse)

    if args.out:
        summary = go(args.out)
    else:
        with tempfile.TemporaryDirectory(prefix="twin-gap-bench-") as tmp:
            summary = go(tmp)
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

    ool = s["out_of_library"]
    not_scored = ", ".join(f"{n} {k}" for k, n in s["params_not_scored"].items()) or "none"
    physical = (s["physical_range_violations"] if s["physical_range_violations"] is not None
                else s["physical_range_note"])
    lines = [f"gap benchmark '{s['size']}' on the {s['plant']} plant: {s['cases']} "
             f"recordings of {s['duration_s']:.0f} s ({s['cases_by_kind']})",
             f"top-1 accuracy: {pct(s['top1_accuracy'])} (single effects "
             f"{pct(s['top1_accuracy_single'])}, inertial and geometric parameter errors "
             f"{pct(s['top1_accuracy_inertial'])})",
             f"'none' claimed with an effect present: {s['none_claimed_when_present']}",
             f"fitted parameters within 10 %: {pct(s['params_within_10pct'])} of "
             f"{s['params_scored']} (median error {pct(s['param_error_median'])}, max "
             f"{pct(s['param_error_max'])}); not scored: {not_scored}",
             f"out of library: {ool['correct']} of {ool['cases']} correct (unexplained "
             f"{ool['verdict_unexplained']}, axis {ool['axis_right']}, band "
             f"{ool['band_right']}; black-box model reported {ool['missing_reported']}: "
             f"pole within 10 % {ool['missing_pole_within_10pct']} (of the plant's mount "
             f"mode {ool['missing_pole_within_10pct_of_mode']}), input right "
             f"{ool['missing_input_right']})",
             f"diagnoses with parameters out of their physical range: {physical}",
             f"median held-out shrink where a library effect was present: "
             f"{pct(s['median_shrink_present'])}",
             f"diagnosis wall time, median: {s['diagnosis_wall_s_median']:.1f} s "
             f"({s['jobs']} jobs)", "confusion (truth -> verdicts):"]
    for truth, got in sorted(s["confusion"].items()):
        lines.append(f"  {truth:45s} " + ", ".join(f"{k}: {v}" for k, v in sorted(got.items())))
    return "\n".join(lines)
