"""``twin bench model|comfort|ident|live|serve|gap|plant|stop``: benchmarks that print figures."""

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
    i = bsub.add_parser("ident", help="stepped-sine response estimate and fit of a full record")
    i.add_argument("--repeats", type=int, default=5)
    i.add_argument("--json", action="store_true")
    i.set_defaults(func=_ident)
    from twin.live import bench as live_bench
    v = bsub.add_parser("live", help="zenoh and twin latency side by side, cars per core")
    live_bench.add_arguments(v)
    v.set_defaults(func=live_bench.report)
    from twin.server import bench as serve_bench
    s = bsub.add_parser("serve", help="cars on the bus, twin serve, browser streams: API "
                                      "latency, drops")
    serve_bench.add_arguments(s)
    s.set_defaults(func=serve_bench.report)
    from twin.gap import bench as gap_bench
    g = bsub.add_parser("gap", help="gap diagnosis of a five-minute 1 kHz recording on one core")
    gap_bench.add_arguments(g)
    g.set_defaults(func=gap_bench.report)
    from twin.tower import bench as plant_bench
    t = bsub.add_parser("plant", help="the tower emulator's plants, native and MuJoCo: "
                                      "sensor seconds per wall second")
    plant_bench.add_arguments(t)
    t.set_defaults(func=plant_bench.report)
    from twin.server import stop_bench
    st = bsub.add_parser("stop", help="SIGTERM to twin serve after mixed use: how long "
                                      "until every part is gone")
    stop_bench.add_arguments(st)
    st.set_defaults(func=stop_bench.report)
    from twin.server import fault_bench
    fb = bsub.add_parser("faults", help="kill -9 of the emulator, a live worker, the recorder, "
                                        "the server and the router: what recovers, how fast, "
                                        "what is lost")
    fault_bench.add_arguments(fb)
    fb.set_defaults(func=fault_bench.report)
    from twin.server import soak_bench
    sk = bsub.add_parser("soak", help="twin serve for N minutes, 5 cars and the dashboard "
                                      "streaming: memory and descriptors flat, nothing lost")
    soak_bench.add_arguments(sk)
    sk.set_defaults(func=soak_bench.report)


def _comfort(args: argparse.Namespace) -> int:
    from twin.comfort import bench
    argv = ["--repeats", str(args.repeats)] + (["--json"] if args.json else [])
    return bench.main(argv)


def _ident(args: argparse.Namespace) -> int:
    from twin.ident import bench
    return bench.main(["--repeats", str(args.repeats)] + (["--json"] if args.json else []))
