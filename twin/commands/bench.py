"""``twin bench model|comfort``: benchmarks that print figures (median of several runs)."""

from __future__ import annotations

import argparse


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks")
    bsub = p.add_subparsers(dest="bench_command", metavar="WHAT", required=True)
    from twin.sim import bench as model_bench
    m = bsub.add_parser("model", help="the nonlinear twin's speed and accuracy")
    model_bench.add_arguments(m)
    m.set_defaults(func=model_bench.report)
    c = bsub.add_parser("comfort", help="one hour of 1 kHz three-axis comfort analysis")
    c.add_argument("--repeats", type=int, default=5)
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=_comfort)


def _comfort(args: argparse.Namespace) -> int:
    from twin.comfort import bench
    argv = ["--repeats", str(args.repeats)] + (["--json"] if args.json else [])
    return bench.main(argv)
