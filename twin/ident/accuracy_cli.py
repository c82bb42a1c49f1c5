"""``twin ident benchmark``: the blind check of the identification on the MuJoCo plant."""

from __future__ import annotations

import argparse
import tempfile

from twin.commands.common import help_text


def register(sub) -> None:
    """Add ``benchmark`` to the ``twin ident`` group."""
    b = sub.add_parser(
        "benchmark", help="blind check: fits of MuJoCo-plant recordings with hidden c and d",
        **help_text("Write stepped-sine recordings of the MuJoCo plant (free sledge, sensor "
                    "noise and bias, one actuator's sweep at two amplitudes) with the "
                    "bearing's six parameters drawn within +-40 % of Table 1, fit each "
                    "from its path alone, and only then read the drawn values and score "
                    "errors and 95 % interval coverage. Progress (k of N, elapsed, left) "
                    "goes to stderr.",
                    "twin ident benchmark --size ci --jobs 2",
                    "twin ident benchmark --size ci --out /tmp/ident-bench --json"))
    b.add_argument("--size", default="ci", help="ci or full (config/ident_benchmark.toml)")
    b.add_argument("--out", help="folder for recordings, labels, fits (default: a temp dir)")
    b.add_argument("--jobs", type=int, help="worker processes (default: the cores)")
    b.add_argument("--seed", type=int, help="draw other cases than the config's seed")
    b.add_argument("--config", help="benchmark TOML (default config/ident_benchmark.toml)")
    b.add_argument("--reuse", action="store_true",
                   help="fit the recordings of an earlier run in --out again, not new ones")
    b.add_argument("--json", action="store_true", help="print one JSON object")
    b.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from twin.errors import InputError
    from twin.ident.accuracy import run_benchmark

    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs must be >= 1, got {args.jobs}")
    if args.reuse and not args.out:
        raise InputError("--reuse needs --out, the folder of the earlier run")
    out = args.out or tempfile.mkdtemp(prefix="ident-benchmark-")
    from twin.progress import Progress
    with Progress("twin ident benchmark") as progress:
        summary = run_benchmark(args.size, out, args.jobs, args.seed, args.config,
                                log=progress.log, reuse=args.reuse)
    if args.json:
        from twin.cli import print_json
        print_json(summary)
        return 0
    b = summary["bounds"]
    print(f"{summary['cases']} cases ({summary['size']}, {summary['scenario']}), "
          f"{summary['failed']} failed; recordings {summary['generate_s']:.0f} s, "
          f"fits {summary['identify_s']:.0f} s with {summary['jobs']} jobs")
    print(f"  within c {b['c_rel']:.0%} and d {b['d_rel']:.0%}: "
          f"{summary['within_bounds']} of {summary['cases']}")
    print(f"  c error: median {_pct(summary['c_rel_error_median'])}, "
          f"max {_pct(summary['c_rel_error_max'])}")
    print(f"  d error: median {_pct(summary['d_rel_error_median'])}, "
          f"max {_pct(summary['d_rel_error_max'])}")
    print(f"  95 % intervals holding the truth: {summary['ci95_coverage']:.1%} "
          f"(all six in {summary['cases_all_covered']} cases)")
    print(f"  {'PASSED' if summary['passed'] else 'FAILED'}; details in {out}/summary.json")
    return 0 if summary["passed"] else 1


def _pct(x) -> str:
    return "n/a" if x is None else f"{100 * x:.2f} %"
