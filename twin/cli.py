"""The ``twin`` command line.

Each command group lives in the module that owns it and adds itself with
``register(subparsers)``; every command that reports has ``--json``, which prints one
JSON object and nothing else on stdout. Bad input exits with code 2 and one line on
stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys

from twin.errors import InputError

# Modules that add commands; each has register(subparsers).
COMMAND_MODULES = (
    "twin.commands.params",
    "twin.commands.model",
    "twin.commands.simulate",
    "twin.comfort.cli",
    "twin.commands.bench",
    "twin.record.cli",
    "twin.tower.cli",
    "twin.bus.cli",
    "twin.live.cli",
    "twin.ident.cli",
    "twin.gap.cli",
    "twin.server.serve",
)


class _Parser(argparse.ArgumentParser):
    """argparse exits with 2 on a usage error already; keep its one-line message."""


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="twin", description="Digital twin of the MULTI rope-free elevator car")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def print_json(obj) -> None:
    """Print one JSON object on stdout (the ``--json`` contract)."""
    json.dump(obj, sys.stdout, allow_nan=False)
    sys.stdout.write("\n")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result = args.func(args)
    except InputError as exc:
        print(f"twin: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
