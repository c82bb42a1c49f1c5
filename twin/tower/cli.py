"""``twin emulate`` and ``twin bridge``: the tower side of the data path."""

from __future__ import annotations

import argparse
import logging
import sys
import threading

from twin.bus.cli_common import add_bus_options, bus_config, print_summary, stop_event
from twin.bus.keys import CarKeys
from twin.bus.session import open_session
from twin.commands.common import help_text, load_params
from twin.errors import InputError
from twin.tower.scenario import LAYOUTS


def register(sub: argparse._SubParsersAction) -> None:
    e = sub.add_parser("emulate", help="the tower emulator: plays the car's hardware",
                       **help_text(
        "The tower emulator: a plant of the car (native or MuJoCo) driven by a scenario, "
        "publishing the sensor streams on the bus (it is the hub unless --join), or with "
        "--to-file writing them to a CSV without a bus.",
        "twin emulate --duration 30",
        "twin emulate --scenario fig6_cabin_mode --to-file /tmp/cabin.csv --duration 20"))
    e.add_argument("--scenario", default=None, help="scenario TOML (default: demo)")
    e.add_argument("--params", default=None, help="parameter set of the emulated plant")
    e.add_argument("--plant", choices=("native", "mujoco"), default=None,
                   help="the plant's mechanics: the native free-sledge model or the car "
                        "built in MuJoCo (default: the scenario's [plant] model)")
    e.add_argument("--layout", choices=LAYOUTS, default=None,
                   help="a block as five batches, one per sensor stream, or as one car "
                        "frame (default: the scenario's [bridge] layout)")
    e.add_argument("--speed", type=float, default=1.0,
                   help="times real time (0: as fast as possible)")
    e.add_argument("--udp", default=None, metavar="[HOST:]PORT",
                   help="send the sensor batches as UDP datagrams to a twin bridge on "
                        "HOST:PORT (HOST default 127.0.0.1)")
    e.add_argument("--join", action="store_true",
                   help="connect to the hub instead of being it")
    e.add_argument("--to-file", default=None, metavar="CSV",
                   help="write the scenario to a CSV file, no bus (needs --duration)")
    e.add_argument("--wait", type=float, default=0.0, metavar="S",
                   help="wait up to S s for subscribers on every sensor key (and for "
                        "--peers) before the first sample (default 0: start at once)")
    e.add_argument("--peers", type=int, default=0, metavar="N",
                   help="with --wait: also wait until N peers are connected")
    e.add_argument("--cars", type=int, default=1, metavar="N",
                   help="emulate N cars car1..carN of the tower in this one process, each "
                        "its own plant (scenario seed + index) and streams (default 1)")
    e.add_argument("--step-batches", type=int, default=1, metavar="K",
                   help="with --cars: sensor batches each plant call computes (default 1); "
                        "more cost less per sample, but commands act once per K batches")
    add_bus_options(e)
    e.set_defaults(func=run_emulate)
    b = sub.add_parser("bridge", help="UDP sensor batches to zenoh, as the tower's bridge",
                       **help_text(
        "Receive the tower's UDP datagrams (one multi_twin.v2.SampleBatch each) on the bind "
        "address ([bridge] bind of the bus settings, or --bind; 127.0.0.1 by default) and "
        "publish them on the bus as the tower's bridge does.",
        "twin bridge --udp-port 9870 --duration 30 &",
        "twin emulate --udp 9870 --duration 20"))
    b.add_argument("--bind", default=None, metavar="HOST:PORT",
                   help="where to take the UDP datagrams (default: [bridge] bind of the bus "
                        "settings, 127.0.0.1:0; port 0: any free one). Another host than "
                        "loopback lets other machines feed the twin")
    b.add_argument("--udp-port", type=int, default=None, metavar="PORT",
                   help="the port of the bind address only (0: any free one)")
    b.add_argument("--car", default=None, metavar="TOWER/CAR")
    b.add_argument("--join", action="store_true",
                   help="connect to the hub instead of being it")
    add_bus_options(b)
    b.set_defaults(func=run_bridge)


def run_emulate(args: argparse.Namespace) -> int:
    from twin.tower.emulator import Emulator
    from twin.tower.offline import write_scenario_csv
    from twin.tower.scenario import load_scenario
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    scenario = load_scenario(args.scenario)
    if args.plant is not None:
        scenario.values["plant"]["model"] = args.plant
    if args.layout is not None:
        scenario.values["bridge"]["layout"] = args.layout
    params = load_params(args)
    if args.to_file:
        if not args.duration:
            raise InputError("--to-file needs --duration S")
        path = write_scenario_csv(scenario, args.duration, args.to_file, params)
        return print_summary(args, {"csv": str(path), "duration_s": args.duration})
    if args.cars != 1 or args.step_batches != 1:
        return run_fleet(args, scenario, params)
    cfg = bus_config(args)
    join = args.join or args.udp is not None
    session = open_session(cfg, is_hub=not join)
    target = _udp_target(args.udp) if args.udp is not None else None
    em = Emulator(scenario, session, target, params, cfg.tower, cfg.car)
    summary = _run_until_stopped(args, session, em, em.keys.base, cfg.hub, scenario.name)
    return print_summary(args, summary)


def _udp_target(text: str) -> tuple[str, int]:
    """``--udp``: PORT (on 127.0.0.1) or HOST:PORT."""
    from twin.tower.udp import parse_address
    return parse_address(f"127.0.0.1:{text}" if text.isdigit() else text, "--udp")


def _run_until_stopped(args, session, runner, what: str, hub: str, scenario_name: str):
    """Announce, wait for the subscribers if asked, run until the duration or a signal,
    and close the emulator (one car or a fleet) and its session."""
    print(f"twin emulate: {what} on {hub} ({scenario_name})", file=sys.stderr, flush=True)
    stop = stop_event(None)
    try:
        if args.wait > 0:
            _wait_for_subscribers(session, runner, args.wait, args.peers, stop)
        return runner.run(args.duration, args.speed, stop)
    finally:
        runner.close()
        session.close()


def run_fleet(args: argparse.Namespace, scenario, params) -> int:
    """``twin emulate --cars N``: N cars in one process (see :class:`Fleet`)."""
    from twin.tower.emulator import Fleet
    if args.cars < 1 or args.step_batches < 1:
        raise InputError("--cars and --step-batches must be at least 1")
    if args.udp is not None:
        raise InputError("--udp sends one car's frames to one bridge: not with --cars")
    cfg = bus_config(args)
    session = open_session(cfg, is_hub=not args.join)
    fleet = Fleet(scenario, session, params, cfg.tower, args.cars, args.step_batches)
    summary = _run_until_stopped(args, session, fleet, fleet.describe(), cfg.hub,
                                 scenario.name)
    _warn_if_behind(summary, fleet.block_s)
    return print_summary(args, summary)


def _warn_if_behind(summary: dict, block_s: float) -> None:
    if summary["late_batches"]:
        print(f"twin emulate: fell behind real time: {summary['late_batches']} batches "
              f"more than {block_s * 1e3:g} ms late, at worst {summary['behind_s_max']:.3f}"
              f" s (cpu {summary['cpu_s']:.1f} s in {summary['wall_s']:.1f} s)",
              file=sys.stderr, flush=True)


def _wait_for_subscribers(session, em, wait_s: float, peers: int, stop) -> None:
    """Block until every publisher matches a subscriber and ``peers`` peers are
    connected (or ``wait_s`` passed), then let late declarations settle briefly."""
    import time
    deadline = time.monotonic() + wait_s
    while time.monotonic() < deadline and not stop.is_set():
        matched = all(p.matched for p in em.publishers.values())
        if matched and len(list(session.info.peers_zid())) >= peers:
            time.sleep(0.3)  # declarations of a just-connected peer follow its link
            print("twin emulate: subscribers ready", file=sys.stderr, flush=True)
            return
        time.sleep(0.02)
    print("twin emulate: waited in vain for subscribers, starting", file=sys.stderr,
          flush=True)


def run_bridge(args: argparse.Namespace) -> int:
    from twin.tower.bridge import Bridge
    from twin.tower.udp import check_datagram_limit, parse_address
    logging.basicConfig(level=logging.WARNING, format="%(name)s: %(message)s")
    cfg = bus_config(args)
    tower, car = (args.car.split("/", 1) if args.car else (cfg.tower, cfg.car))
    settings = args.bus or "config/bus.toml"
    where = "--bind" if args.bind is not None else f"{settings}: [bridge] bind"
    bind = parse_address(args.bind if args.bind is not None else cfg.bridge_bind, where)
    if args.udp_port is not None:
        bind, where = (bind[0], args.udp_port), f"{where} with --udp-port"
    check_datagram_limit(cfg.bridge_max_datagram_bytes,
                         f"{settings}: [bridge] max_datagram_bytes")
    session = open_session(cfg, is_hub=not args.join)
    bridge = Bridge(session, CarKeys(tower, car), bind, cfg.bridge_max_datagram_bytes, where)
    host, port = bridge.address[:2]
    print(f"twin bridge: udp {host}:{port} -> {bridge.keys.base}", file=sys.stderr,
          flush=True)
    stop = stop_event(args.duration)
    def subscribed():
        print("twin bridge: every stream has a subscriber", file=sys.stderr, flush=True)
    thread = threading.Thread(target=bridge.run, args=(stop, subscribed), daemon=True)
    thread.start()
    stop.wait()
    thread.join(timeout=1)
    summary = bridge.report()
    bridge.close()
    session.close()
    return print_summary(args, summary)

