"""``twin router``: a zenoh router in Python, for clients on several machines.

The docker compose file uses the ``eclipse/zenoh`` image; this is the same role without
docker. Clients reach it with ``mode = "client"`` and ``hub`` set to its endpoint in
``config/bus.toml`` (or ``--bus`` with such a file).
"""

from __future__ import annotations

import argparse
import sys

from twin.bus.cli_common import stop_event
from twin.commands.common import help_text
from twin.errors import InputError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("router", help="a zenoh router (clients connect to it)", **help_text(
        "A zenoh router in Python, for clients on several machines (the docker compose "
        "file's eclipse/zenoh without docker); clients reach it with mode = \"client\" and "
        "hub set to its endpoint in the bus settings.",
        "twin router --listen tcp/127.0.0.1:7447 --duration 60"))
    p.add_argument("--listen", default="tcp/127.0.0.1:7447",
                   help="endpoint to listen on (default tcp/127.0.0.1:7447)")
    p.add_argument("--duration", type=float, default=None, metavar="S")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import zenoh

    from twin.bus.session import router_json
    try:
        session = zenoh.open(zenoh.Config.from_json5(router_json(args.listen)))
    except Exception as exc:
        raise InputError(f"cannot open a zenoh router on {args.listen}: {exc}") from None
    print(f"twin router: listening on {args.listen}", file=sys.stderr, flush=True)
    stop_event(args.duration).wait()
    session.close()
    return 0
