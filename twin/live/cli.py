"""``twin live``: run the twin on the bus for a set of cars."""

from __future__ import annotations

import argparse
import logging
import sys
import time

from twin.bus.cli_common import add_bus_options, bus_config, print_summary, stop_event
from twin.bus.session import open_session
from twin.commands.common import help_text, load_params
from twin.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("live", help="the running twin: follows cars on the bus", **help_text(
        "The running twin: follows every car matching --cars on the bus, publishes its "
        "prediction, residual and health, and at the end prints each car's health. With "
        "nothing received after [bus] no_data_warning_s of config/cli.toml it warns on "
        "stderr.\n\n"
        "Exit status: 0 when it followed data, 1 when it ended having received nothing (the "
        "hub unreachable, or no car publishing), 2 on bad input.",
        "twin emulate --duration 30 &   # the tower side, the hub",
        "twin live --duration 10 --json",
        "twin live --worker --bus client.toml   # one of several, behind a router"))
    p.add_argument("--cars", default="multi/*/*",
                   help="key expression of the cars to follow (default: multi/*/*)")
    p.add_argument("--params", default=None, help="the twin's parameter set")
    p.add_argument("--hub-self", action="store_true",
                   help="be the hub (default: connect to it)")
    p.add_argument("--worker", action="store_true",
                   help="be one of several twin workers: follow only this worker's share "
                        "of the cars, taken over from or handed to the other workers on "
                        "the bus as they stop and start (twin.live.worker)")
    p.add_argument("--worker-id", default=None, metavar="ID",
                   help="with --worker: this worker's name (default: <host>-<pid>)")
    add_bus_options(p)
    p.set_defaults(func=run)
    f = sub.add_parser("fleet", help="the twin workers: which follows which car, handovers",
                       **help_text(
        "Watch the twin workers on the bus (twin live --worker): which worker follows "
        "which car, the workers that join and leave, and every handover of a car with its "
        "gap (sensor time no twin covered, wall time since the old worker's last output). "
        "At the end it prints the summary.\n\n"
        "Exit status: 0 when it saw a car's output or a worker, 1 when it saw nothing, 2 "
        "on bad input.",
        "twin fleet --bus client.toml --duration 30 --json"))
    f.add_argument("--cars", default="twin/*/*",
                   help="key expression of the twins to watch (default: twin/*/*)")
    add_bus_options(f)
    f.set_defaults(func=run_fleet)


def run(args: argparse.Namespace) -> int:
    from twin.live.runner import LiveTwin
    from twin.progress import nothing_received, watch_bus
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    params = load_params(args)
    cfg = bus_config(args)
    if args.worker_id is not None and not args.worker:
        raise InputError("--worker-id: only with --worker")
    session = open_session(cfg, is_hub=args.hub_self)
    worker = None
    if args.worker:
        from twin.live.worker import Worker
        logging.getLogger("twin.live.worker").setLevel(logging.INFO)
        try:
            worker = Worker(session, args.cars, params, worker_id=args.worker_id)
        except InputError:
            session.close()
            raise
        twin = worker.twin
        print(f"twin live: worker {worker.id} following its share of {args.cars} via "
              f"{cfg.hub}", file=sys.stderr, flush=True)
    else:
        twin = LiveTwin(session, args.cars, params)
        print(f"twin live: following {args.cars} via {cfg.hub}", file=sys.stderr, flush=True)
    stop = stop_event(args.duration)
    watch_bus("twin live", args.cars, cfg, lambda: bool(twin.cars or twin.drops.counts), stop)
    while not stop.is_set():
        time.sleep(0.05)
    (worker or twin).close()
    summary = {"cars": {k: twin.health(rt) for k, rt in twin.cars.items()},
               "drops": twin.drops.as_dict()}
    if worker is not None:
        summary["worker"] = {**worker.health(), "events": worker.events}
    session.close()
    status = 0 if summary["cars"] or summary["drops"] else \
        nothing_received("twin live", args.cars, cfg)
    return print_summary(args, summary, status)


def run_fleet(args: argparse.Namespace) -> int:
    from twin.live.fleet import FleetWatch
    from twin.progress import nothing_received, watch_bus
    cfg = bus_config(args)
    session = open_session(cfg)
    watch = FleetWatch(session, args.cars)
    print(f"twin fleet: watching {args.cars} via {cfg.hub}", file=sys.stderr, flush=True)
    stop = stop_event(args.duration)
    watch_bus("twin fleet", args.cars, cfg, lambda: bool(watch.cars or watch.alive), stop)
    stop.wait()
    summary = watch.snapshot()
    watch.close()
    session.close()
    status = 0 if summary["cars"] or summary["workers"] else \
        nothing_received("twin fleet", args.cars, cfg)
    return print_summary(args, summary, status)
