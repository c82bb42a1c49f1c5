"""``twin bench model|comfort|ident|live|fleet|serve|gap|plant|stop|faults|soak``:
benchmarks that print figures."""

from __future__ import annotations

import argparse
import importlib

from twin.commands.common import help_text

# benchmarks whose module gives add_arguments(parser) and report(args), in help order:
# name, module, help, description, example
MODULE_BENCHES = (
    ("model", "twin.sim.bench", "the nonlinear twin's speed and accuracy",
     "Times the 3-DOF nonlinear twin on one core (RK4 in blocks, per sample, the "
     "exponential integrator) against an adaptive DOP853 baseline, and its accuracy.",
     "twin bench model --seconds 5 --repeats 3"),
    ("live", "twin.live.bench", "zenoh and twin latency side by side, cars per core",
     "Latency of zenoh alone and of the live twin on the bus, side by side, and how many "
     "cars one core follows.",
     "twin bench live --bus-seconds 2 --sim-seconds 5"),
    ("fleet", "twin.live.fleet_bench", "the router's, a twin worker's, a view's and a "
                                       "recorder's cost, and what 1000 cars need",
     "Messages a second through a zenoh router against peer to peer, a twin worker's CPU "
     "per car end to end with five sensor streams and with car frames, the server's as a "
     "view, a recorder's, and the workers, routers, views and recorders a fleet needs "
     "from them.",
     "twin bench fleet --seconds 5 --cars 4"),
    ("serve", "twin.server.bench", "cars on the bus, twin serve, browser streams: API "
                                   "latency, drops",
     "Emulated cars on the bus, twin serve following them and browser streams: API latency "
     "and drops under load.",
     "twin bench serve --duration 20 --baseline 5 --cars 5 --streams 2"),
    ("gap", "twin.gap.bench", "gap diagnosis of a fifteen-minute 1 kHz recording on one core",
     "Reads, replays and diagnoses a long 1 kHz recording on one core, median of --repeats.",
     "twin bench gap --repeats 1 --duration-s 120"),
    ("plant", "twin.tower.bench", "the tower emulator's plants, native and MuJoCo: "
                                  "sensor seconds per wall second",
     "Sensor seconds per wall second of the tower emulator's plants, native and MuJoCo.",
     "twin bench plant --seconds 5 --repeats 3"),
    ("stop", "twin.server.stop_bench", "SIGTERM to twin serve after mixed use: how long "
                                       "until every part is gone",
     "Sends SIGTERM to twin serve after mixed use and measures how long until every part "
     "is gone.",
     "twin bench stop --repeats 5"),
    ("faults", "twin.server.fault_bench", "kill -9 of the emulator, a live worker, the "
                                          "recorder, the server and the router: what "
                                          "recovers, how fast, what is lost",
     "Kills (-9) the emulator, a live worker, the recorder, the server or the router and "
     "reports what recovers, how fast, and what is lost.",
     "twin bench faults --cases live record"),
    ("soak", "twin.server.soak_bench", "twin serve for N minutes, 5 cars and the dashboard "
                                       "streaming: memory and descriptors flat, nothing lost",
     "Runs twin serve for --minutes with cars on the bus and the dashboard streaming; "
     "checks that memory and descriptors stay flat and nothing is lost.",
     "twin bench soak --minutes 2 --no-browser"),
)


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("bench", help="benchmarks", **help_text(
        "Benchmarks that print figures (speed, latency, recovery). They load the machine: "
        "run one at a time. A status line on stderr every few seconds says how long one "
        "has run.",
        "twin bench model --seconds 5 --repeats 3", "twin bench comfort --repeats 3 --json"))
    bsub = p.add_subparsers(dest="bench_command", metavar="WHAT", required=True)
    for bench in MODULE_BENCHES[:1]:
        _add_module_bench(bsub, *bench)
    c = bsub.add_parser("comfort", help="one hour of 1 kHz three-axis comfort analysis",
                        **help_text("Times the comfort analysis of one hour of 1 kHz "
                                    "three-axis data (median of --repeats) against a plain "
                                    "sosfilt baseline.", "twin bench comfort --repeats 3"))
    c.add_argument("--repeats", type=int, default=5)
    c.add_argument("--json", action="store_true")
    c.set_defaults(func=_with_progress("comfort", _comfort))
    i = bsub.add_parser("ident", help="stepped-sine response estimate and fit of a full record",
                        **help_text("Times the stepped-sine response estimate and the "
                                    "gray-box fit of a full synthetic record (median of "
                                    "--repeats).", "twin bench ident --repeats 3"))
    i.add_argument("--repeats", type=int, default=5)
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=_with_progress("ident", _ident))
    for bench in MODULE_BENCHES[1:]:
        _add_module_bench(bsub, *bench)


def _add_module_bench(bsub, name: str, module: str, help_text_: str, description: str,
                      example: str) -> None:
    bench = importlib.import_module(module)
    parser = bsub.add_parser(name, help=help_text_, **help_text(description, example))
    bench.add_arguments(parser)
    parser.set_defaults(func=_with_progress(name, bench.report))


def _with_progress(name: str, func):
    """``func`` with a status line on stderr while it runs longer than a few seconds."""
    def run(args: argparse.Namespace) -> int:
        from twin.progress import Progress
        with Progress(f"twin bench {name}"):
            return func(args)
    return run


def _comfort(args: argparse.Namespace) -> int:
    from twin.comfort import bench
    argv = ["--repeats", str(args.repeats)] + (["--json"] if args.json else [])
    return bench.main(argv)


def _ident(args: argparse.Namespace) -> int:
    from twin.ident import bench
    return bench.main(["--repeats", str(args.repeats)] + (["--json"] if args.json else []))
