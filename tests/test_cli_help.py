"""Every ``twin`` subcommand's help: a description and examples that the real parser
accepts; the table of output options names real options and misses none."""

import argparse
import shlex
from pathlib import Path

from twin.cli import COMMAND_DESTS, OUTPUTS, build_parser, command_path

ROOT = Path(__file__).resolve().parents[1]
# dests of options that name a file or folder a command writes
OUTPUT_NAMES = {"out", "plot", "mat", "report", "to_file", "plant_out"}


def subcommands(parser: argparse.ArgumentParser, path=()):
    """(path, parser) of every subcommand, groups included, depth first."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                yield (*path, name), sub
                yield from subcommands(sub, (*path, name))


def examples(sub: argparse.ArgumentParser) -> list[str]:
    """The example commands of a help epilog, without comments and a trailing '&'."""
    lines = (sub.epilog or "").splitlines()
    assert lines and lines[0] == "examples:", f"{sub.prog}: no examples"
    return [line.split("#")[0].strip().rstrip("&").strip() for line in lines[1:]]


def test_every_subcommand_has_a_description_and_a_working_example():
    parser = build_parser()
    seen = list(subcommands(parser))
    assert len(seen) > 30, [p for p, _ in seen]
    for path, sub in seen:
        assert sub.description and len(sub.description) > 30, f"{sub.prog}: no description"
        assert isinstance(sub.formatter_class, type) and issubclass(
            sub.formatter_class, argparse.RawDescriptionHelpFormatter), sub.prog
        own = 0
        for ex in examples(sub):
            words = shlex.split(ex)
            assert words[0] == "twin", f"{sub.prog}: example {ex!r}"
            args = parser.parse_args(words[1:])  # exits (SystemExit) if it does not parse
            own += command_path(args)[:len(path)] == path
            for w in words:  # the repository's files an example names are there
                if w.startswith(("tests/", "config/")):
                    assert (ROOT / w).exists(), f"{sub.prog}: {w} in {ex!r}"
        assert own, f"{sub.prog}: no example of this command itself"
        assert "examples:" in sub.format_help()


def test_output_table_names_every_output_option():
    parser = build_parser()
    dests = {path: {a.dest for a in sub._actions} for path, sub in subcommands(parser)}
    for path, names in OUTPUTS.items():
        assert path in dests, path
        assert set(names) <= dests[path], (path, set(names) - dests[path])
    for path, sub in subcommands(parser):
        for a in sub._actions:
            takes_value = a.nargs != 0 and not isinstance(a, argparse._SubParsersAction)
            if takes_value and (a.dest in OUTPUT_NAMES or a.dest.endswith("_out")):
                assert a.dest in OUTPUTS.get(path, ()), \
                    f"twin {' '.join(path)} {a.dest}: add it to twin.cli.OUTPUTS"
        for a in sub._actions:
            if isinstance(a, argparse._SubParsersAction):
                assert a.dest in COMMAND_DESTS, (path, a.dest)
