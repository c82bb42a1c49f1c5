"""The ``twin`` command line.

Each command group lives in the module that owns it and adds itself with
``register(subparsers)``; every command that reports has ``--json``, which prints one
JSON object and nothing else on stdout. Bad input exits with code 2 and one line on
stderr, never a traceback; a Python warning raised while a command runs is printed the
same way (``twin: warning: ...``), once per message. An output path whose folder does
not exist is bad input (:data:`OUTPUTS`). Long commands report progress on stderr
(:mod:`twin.progress`).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import json
import sys
import warnings

from twin.blas import limit_blas_threads
from twin.errors import InputError, output_path

DISTRIBUTION = "multi-twin"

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


def installed_version() -> str:
    """The version of the installed distribution (``multi-twin``, pyproject.toml)."""
    try:
        return importlib.metadata.version(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:  # a checkout on PYTHONPATH only
        return "(not installed)"


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="twin", description="Digital twin of the MULTI rope-free elevator car")
    parser.add_argument("--version", action="version", version=f"twin {installed_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def print_json(obj) -> None:
    """Print one JSON object on stdout (the ``--json`` contract)."""
    json.dump(obj, sys.stdout, allow_nan=False)
    sys.stdout.write("\n")


def main(argv: list[str] | None = None) -> int:
    limit_blas_threads()
    parser = build_parser()
    args = parser.parse_args(argv)
    with warnings.catch_warnings():
        warnings.showwarning = _warning_printer()
        try:
            check_output_folders(args)
            result = args.func(args)
        except InputError as exc:
            print(f"twin: error: {exc}", file=sys.stderr)
            return 2
        except BrokenPipeError:
            return 0
    return int(result or 0)


def _warning_printer():
    """A ``warnings.showwarning`` that prints ``twin: warning: MESSAGE`` on stderr, like
    the errors, once per message (not Python's file, line and source)."""
    shown: set[str] = set()

    def show(message, category, filename, lineno, file=None, line=None) -> None:
        text = str(message)
        if text not in shown:
            shown.add(text)
            print(f"twin: warning: {text}", file=sys.stderr, flush=True)
    return show


# ---- output paths ----------------------------------------------------------------------
# The options that name a file or folder a command writes, by command (the names from
# ``twin`` down) and argparse ``dest``. Their folder must exist: a typo in a path is an
# error, not a new folder tree. A default path (None here; ``twin simulate``'s out/) is
# the project's own and is made. tests/test_cli_help.py checks each entry is an option.
OUTPUTS: dict[tuple[str, ...], tuple[str, ...]] = {
    ("simulate",): ("out", "plant_out"),
    ("comfort",): ("plot", "report"),
    ("record",): ("out",),
    ("recording", "import"): ("out",),
    ("recording", "export"): ("out",),
    ("emulate",): ("to_file",),
    ("ident", "frf"): ("plot", "mat"),
    ("ident", "fit"): ("plot",),
    ("ident", "synth"): ("out",),
    ("ident", "benchmark"): ("out",),
    ("gap",): ("out",),
}
# argparse ``dest`` of each level's subcommand, from the top
COMMAND_DESTS = ("command", "params_command", "model_command", "bench_command",
                 "recording_command", "ident_command")


def command_path(args: argparse.Namespace) -> tuple[str, ...]:
    """The subcommand names chosen on the command line, ``("ident", "frf")``."""
    return tuple(getattr(args, d) for d in COMMAND_DESTS if getattr(args, d, None))


def check_output_folders(args: argparse.Namespace) -> None:
    """Refuse (InputError, exit code 2) an output path whose folder does not exist."""
    for dest in OUTPUTS.get(command_path(args), ()):
        value = getattr(args, dest, None)
        if value is None:  # not asked for, or the command's default
            continue
        output_path(value)


if __name__ == "__main__":
    sys.exit(main())
