"""``twin bench model|comfort|ident|live|serve|gap|plant|stop|faults|soak``: benchmarks that
print figures."""

from __future__ import annotations

import argparse
import importlib

# benchmarks whose module gives add_arguments(parser) and report(args), in help order
MODULE_BENCHES = (
    ("model", "twin.sim.bench", "the nonlinear twin's speed and accuracy"),
    ("live", "twin.live.bench", "zenoh and twin latency side by side, cars per core"),
    ("serve", "twin.server.bench", "cars on the bus, twin serve, browser streams: API "
                                   "latency, drops"),
    ("gap", "twin.gap.bench", "gap diagnosis of a fifteen-minute 1 kHz recording on one core"),
    ("plant", "twin.tower.bench", "the tower emulator's plants, native and MuJoCo: "
                                  "sensor seconds per wall second"),
    ("stop", "twin.server.stop_bench", "SIGTERM to twin serve after mixed use: how long "
                                       "until every part is gone"),
    ("faults", "twin.server.fault_bench", "kill -9 of the emulator, a live worker, the "
                                          "recorder, the server and the router: what "
                                          "recovers, how fast, what is lost"),
    ("soak", "twin.server.soak_bench", "twin serve for N minutes, 5 cars and the dashboard "
                                       "streaming: memory and descriptors flat, nothing lost"),
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks")
    bsub = p.add_subparsers(dest="bench_command", metavar="WHAT", required=True)
    for name, module, help_text in MODULE_BENCHES[:1]:
        _add_module_bench(bsub, name, module, help_text)
    c = bsub.add_parser("comfort", help="one hour of 1 kHz three-axis comfort analysis")
    c.add_argument("--repeats", type=int, default=5)
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=_comfort)
    i = bsub.add_parser("ident", help="stepped-sine response estimate and fit of a full record")
    i.add_argument("--repeats", type=int, default=5)
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=_ident)
    for name, module, help_text in MODULE_BENCHES[1:]:
        _add_module_bench(bsub, name, module, help_text)


def _add_module_bench(bsub, name: str, module: str, help_text: str) -> None:
    bench = importlib.import_module(module)
    parser = bsub.add_parser(name, help=help_text)
    bench.add_arguments(parser)
    parser.set_defaults(func=bench.report)


def _comfort(args: argparse.Namespace) -> int:
    from twin.comfort import bench
    argv = ["--repeats", str(args.repeats)] + (["--json"] if args.json else [])
    return bench.main(argv)


def _ident(args: argparse.Namespace) -> int:
    from twin.ident import bench
    return bench.main(["--repeats", str(args.repeats)] + (["--json"] if args.json else []))
