"""Options shared by the command groups."""

from __future__ import annotations

import argparse

from twin import params as params_mod


def add_params_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", metavar="TOML", default=None,
                   help="parameter set (default: config/multi_rottweil.toml)")


def add_json_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def load_params(args: argparse.Namespace) -> params_mod.Params:
    return params_mod.load(args.params)


def table(rows: list[list[str]], header: list[str]) -> str:
    """A plain fixed-width text table."""
    widths = [max(len(str(r[k])) for r in [header, *rows]) for k in range(len(header))]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [fmt.format(*header), fmt.format(*("-" * w for w in widths))]
    lines += [fmt.format(*map(str, r)) for r in rows]
    return "\n".join(lines)
