"""``twin live``: run the twin on the bus for a set of cars."""

from __future__ import annotations

import argparse
import logging
import sys
import time
import warnings

from twin.bus.cli_common import add_bus_options, bus_config, stop_event
from twin.bus.session import open_session
from twin.commands.common import help_text


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("live", help="the running twin: follows cars on the bus", **help_text(
        "The running twin: follows every car matching --cars on the bus, publishes its "
        "prediction, residual and health, and at the end prints each car's health. With "
        "nothing received after [bus] no_data_warning_s of config/cli.toml it warns on "
        "stderr.\n\n"
        "Exit status: 0 when it followed data, 1 when it ended having received nothing (the "
        "hub unreachable, or no car publishing), 2 on bad input.",
        "twin emulate --duration 30 &   # the tower side, the hub",
        "twin live --duration 10 --json"))
    p.add_argument("--cars", default="multi/*/*",
                   help="key expression of the cars to follow (default: multi/*/*)")
    p.add_argument("--params", default=None, help="the twin's parameter set")
    p.add_argument("--hub-self", action="store_true",
                   help="be the hub (default: connect to it)")
    add_bus_options(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from twin import params as params_mod
    from twin.live.runner import LiveTwin
    from twin.progress import nothing_received, watch_bus
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        params = params_mod.load(args.params)
    cfg = bus_config(args)
    session = open_session(cfg, is_hub=args.hub_self)
    twin = LiveTwin(session, args.cars, params)
    print(f"twin live: following {args.cars} via {cfg.hub}", file=sys.stderr, flush=True)
    stop = stop_event(args.duration)
    watch_bus("twin live", args.cars, cfg, lambda: bool(twin.cars or twin.drops.counts), stop)
    while not stop.is_set():
        time.sleep(0.05)
    twin.close()
    summary = {"cars": {k: twin.health(rt) for k, rt in twin.cars.items()},
               "drops": twin.drops.as_dict()}
    session.close()
    status = 0 if summary["cars"] or summary["drops"] else \
        nothing_received("twin live", args.cars, cfg)
    if args.json:
        from twin.cli import print_json
        print_json(summary)
    else:
        print(summary, file=sys.stderr)
    return status
