"""Reading and checking the TOML settings files under ``config/``.

Each settings file is a set of sections of typed keys. :func:`validate_sections` checks
one against a schema ``{section: {key: type}}`` and raises
:class:`~twin.errors.InputError` naming the file and the key for an unknown or missing
section or key, a wrong type or a sign out of range, so a typo is never a silent
default.
"""

from __future__ import annotations

import tomllib
from pathlib import Path

from twin.errors import InputError


def read_toml(path: str | Path) -> dict:
    """Parse a TOML file; a missing file or bad syntax is an InputError naming it."""
    path = Path(path)
    try:
        return tomllib.loads(path.read_text())
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    except tomllib.TOMLDecodeError as exc:
        raise InputError(f"{path}: not valid TOML ({exc})") from None


def validate_sections(raw: dict, schema: dict[str, dict[str, type]], where: str,
                      non_negative: frozenset[tuple[str, str]] = frozenset(),
                      extra_top_level: tuple[str, ...] = ()) -> dict[str, dict]:
    """Check ``raw`` against ``schema``; return ``{section: {key: value}}`` (floats for
    float keys given as integers). Numbers must be > 0, or >= 0 for the
    ``(section, key)`` pairs in ``non_negative``."""
    for section in raw:
        if section not in schema and section not in extra_top_level:
            raise InputError(f"{where}: unknown section [{section}] "
                             f"(known: {', '.join(schema)})")
    out: dict[str, dict] = {}
    for section, keys in schema.items():
        table = section_table(raw, section, keys, where)
        out[section] = {key: checked_value(table[key], kind, f"{where}: key '{section}.{key}'",
                                           (section, key) in non_negative)
                        for key, kind in keys.items()}
    return out


def section_table(raw: dict, section: str, keys, where: str) -> dict:
    """``raw[section]``, which must exist and hold exactly ``keys`` (dotted names in the
    errors, so ``section`` may itself be dotted, like ``effects.delay``)."""
    parent = raw
    for part in section.split(".")[:-1]:
        parent = parent.get(part, {})
    table = parent.get(section.split(".")[-1])
    if not isinstance(table, dict):
        raise InputError(f"{where}: missing section [{section}]")
    for key in table:
        if key not in keys:
            raise InputError(f"{where}: unknown key '{section}.{key}'")
    for key in keys:
        if key not in table:
            raise InputError(f"{where}: missing key '{section}.{key}'")
    return table


def checked_value(value, kind: type, name: str, non_negative: bool = False):
    """``value`` as ``kind``; numbers > 0 (or >= 0)."""
    if kind is bool:
        if not isinstance(value, bool):
            raise InputError(f"{name} = {value!r}: expected true or false")
        return value
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or isinstance(value, bool):
        raise InputError(f"{name} = {value!r}: expected {kind.__name__}")
    if kind in (int, float) and not (value >= 0 if non_negative else value > 0):
        raise InputError(f"{name} = {value!r}: must be {'>= 0' if non_negative else '> 0'}")
    return value
