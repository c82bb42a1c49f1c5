"""Options shared by the command groups."""

from __future__ import annotations

import argparse
import textwrap
import warnings

from twin import params as params_mod


def add_params_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--params", metavar="TOML", default=None,
                   help="parameter set (default: config/multi_rottweil.toml)")


def add_json_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", action="store_true", help="print one JSON object on stdout")


def load_params(args: argparse.Namespace) -> params_mod.Params:
    """The set of ``--params`` (default: config/multi_rottweil.toml), its notes
    (:attr:`~twin.params.Params.notes`) told to the user of the command: ``twin.cli``
    prints each once, as ``twin: warning: NOTE``."""
    params = params_mod.load(getattr(args, "params", None))
    for note in params.notes:
        warnings.warn(note, UserWarning, stacklevel=2)
    return params


def table(rows: list[list[str]], header: list[str]) -> str:
    """A plain fixed-width text table."""
    widths = [max(len(str(r[k])) for r in [header, *rows]) for k in range(len(header))]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    lines = [fmt.format(*header), fmt.format(*("-" * w for w in widths))]
    lines += [fmt.format(*map(str, r)) for r in rows]
    return "\n".join(lines)


def help_text(description: str, *examples: str) -> dict:
    """``add_parser`` keywords of a command's help: its description (paragraphs split by
    a blank line, wrapped) and its examples, one command a line, kept as written.

    Every subcommand takes these; ``tests/test_cli_help.py`` checks that each has a
    description and at least one example that the real parser accepts.
    """
    paragraphs = (textwrap.fill(" ".join(par.split()), 88, break_on_hyphens=False)
                  for par in description.split("\n\n"))
    lines = "\n".join(f"  {line}" for ex in examples for line in ex.splitlines())
    return {"description": "\n\n".join(paragraphs), "epilog": f"examples:\n{lines}",
            "formatter_class": argparse.RawDescriptionHelpFormatter}
