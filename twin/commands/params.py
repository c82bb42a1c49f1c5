"""``twin params show``: the parameter set in use, with units and sources."""

from __future__ import annotations

import argparse

from twin import params as params_mod
from twin.commands.common import add_json_option, add_params_option, help_text, table


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("params", help="parameter sets", **help_text(
        "Parameter sets of the car (config/multi_rottweil.toml: Table 1 of the paper and "
        "the values chosen where it gives none).",
        "twin params show"))
    psub = p.add_subparsers(dest="params_command", metavar="ACTION", required=True)
    show = psub.add_parser("show", help="show (and validate) a parameter set", **help_text(
        "Load and validate a parameter set and list every parameter with its value, unit "
        "and source; the set's notes (Table 1's rounded inertia) are listed as warnings.",
        "twin params show",
        "twin params show --params config/multi_rottweil.toml --json"))
    add_params_option(show)
    add_json_option(show)
    show.set_defaults(func=run_show)


def run_show(args: argparse.Namespace) -> int:
    params = params_mod.load(args.params)
    notes = params.notes
    entries = params.describe()
    if args.json:
        from twin.cli import print_json
        print_json({"source": params.source, "name": params["name"],
                    "parameters": entries, "warnings": notes})
        return 0
    print(f"{params['name']}\n{params.source}\n")
    print(table([[e["key"], _fmt(e["value"]), e["unit"], e["source"]] for e in entries],
                ["key", "value", "unit", "source"]))
    for note in notes:
        print(f"\nwarning: {note}")
    return 0


def _fmt(value) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, list):
        return "[" + ", ".join(_fmt(v) for v in value) + "]"
    return str(value)
