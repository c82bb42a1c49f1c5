"""Reading and checking the TOML settings files under ``config/``.

Each settings file is a set of sections of typed keys. :func:`validate_sections` checks
one against a schema ``{section: {key: kind}}`` and raises
:class:`~twin.errors.InputError` naming the file and the key for an unknown or missing
section or key, a wrong type or a value out of range, so a typo is never a silent
default. A key's kind is one of the :class:`Kind` classes below (numbers with their
bounds, integers, flags, strings, choices, vectors and lists); a module's checks that
span keys come after.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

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


def validate_sections(raw: dict, schema: dict[str, dict[str, Kind]], where: str,
                      extra_top_level: tuple[str, ...] = ()) -> dict[str, dict]:
    """Check ``raw`` against ``schema``; return ``{section: {key: value}}``, each value as
    its kind returns it (floats for numbers given as integers)."""
    for section in raw:
        if section not in schema and section not in extra_top_level:
            raise InputError(f"{where}: unknown section [{section}] "
                             f"(known: {', '.join(schema)})")
    out: dict[str, dict] = {}
    for section, keys in schema.items():
        table = section_table(raw, section, keys, where)
        out[section] = {key: kind.check(table[key], f"{where}: key '{section}.{key}'")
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
    unknown, missing = key_mismatch(table, keys)
    if unknown is not None:
        raise InputError(f"{where}: unknown key '{section}.{unknown}'")
    if missing is not None:
        raise InputError(f"{where}: missing key '{section}.{missing}'")
    return table


def key_mismatch(table: dict, keys) -> tuple[str | None, str | None]:
    """The first key of ``table`` not among ``keys``, and the first of ``keys`` not in
    ``table`` (None: none)."""
    unknown = next((k for k in table if k not in keys), None)
    missing = next((k for k in keys if k not in table), None)
    return unknown, missing


def is_finite_number(x: Any) -> bool:
    """A finite int or float, not a bool."""
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _item_name(name: str, k: int) -> str:
    """``...key 'a.b'`` -> ``...key 'a.b[k]'``: item k of a list key, named as the key."""
    return f"{name[:-1]}[{k}]'" if name.endswith("'") else f"{name}[{k}]"


class Kind:
    """A key's kind: :meth:`check` returns the value as the code uses it, or raises an
    InputError ``"{name} = {value!r}: expected {what}"``."""

    what = "a value"

    def check(self, value, name: str):
        raise NotImplementedError

    def bad(self, value, name: str, what: str | None = None) -> InputError:
        return InputError(f"{name} = {value!r}: expected {what or self.what}")


@dataclass(frozen=True)
class Number(Kind):
    """A number as float: ``low`` "positive" (> 0), "non_negative" (>= 0) or "any"; at
    most ``high`` when given; finite unless ``finite`` is False (inf then means never or
    no limit, NaN is refused all the same)."""

    low: str = "positive"
    high: float | None = None
    finite: bool = True

    @property
    def what(self) -> str:
        bound = {"positive": " > 0", "non_negative": " >= 0", "any": ""}[self.low]
        if self.high is not None:
            bound += f"{' and' if bound else ''} <= {self.high:g}"
        return f"a {'finite ' if self.finite else ''}number{bound}"

    def check(self, value, name: str) -> float:
        number = is_finite_number(value) or (not self.finite and isinstance(value, float)
                                             and math.isinf(value))
        if not number or (self.low == "positive" and value <= 0) \
                or (self.low == "non_negative" and value < 0) \
                or (self.high is not None and value > self.high):
            raise self.bad(value, name)
        return float(value)


@dataclass(frozen=True)
class Integer(Kind):
    """An integer of ``choices`` (None: any >= ``minimum``)."""

    minimum: int = 1
    choices: tuple[int, ...] | None = None

    @property
    def what(self) -> str:
        if self.choices is not None:
            return " or ".join(map(str, self.choices))
        return f"an integer >= {self.minimum}"

    def check(self, value, name: str) -> int:
        if not isinstance(value, int) or isinstance(value, bool) or \
                (self.choices is not None and value not in self.choices) or \
                (self.choices is None and value < self.minimum):
            raise self.bad(value, name)
        return value


@dataclass(frozen=True)
class Flag(Kind):
    """true or false."""

    what = "true or false"

    def check(self, value, name: str) -> bool:
        if not isinstance(value, bool):
            raise self.bad(value, name)
        return value


@dataclass(frozen=True)
class Choice(Kind):
    """One of the strings ``choices``."""

    choices: tuple[str, ...]

    @property
    def what(self) -> str:
        return "one of " + ", ".join(map(repr, self.choices))

    def check(self, value, name: str) -> str:
        if value not in self.choices:
            raise self.bad(value, name)
        return value


@dataclass(frozen=True)
class Text(Kind):
    """Any string."""

    what = "a string"

    def check(self, value, name: str) -> str:
        if not isinstance(value, str):
            raise self.bad(value, name)
        return value


@dataclass(frozen=True)
class Vector(Kind):
    """A list of ``n`` items of kind ``item`` (a list of floats for numbers)."""

    n: int
    item: Kind = Number("any")

    @property
    def what(self) -> str:
        return f"a list of {self.n} ({self.item.what})"

    def check(self, value, name: str) -> list:
        if not isinstance(value, (list, tuple)) or len(value) != self.n:
            raise self.bad(value, name)
        return [self.item.check(v, _item_name(name, k)) for k, v in enumerate(value)]


@dataclass(frozen=True)
class ListOf(Kind):
    """A list of at least ``min_len`` items, each of kind ``item`` (None: unchecked here,
    the module that reads the key checks its items)."""

    item: Kind | None = None
    min_len: int = 0

    @property
    def what(self) -> str:
        of = f" of ({self.item.what})" if self.item is not None else ""
        return f"a list of {self.min_len} or more{of}" if self.min_len else f"a list{of}"

    def check(self, value, name: str) -> list:
        if not isinstance(value, (list, tuple)) or len(value) < self.min_len:
            raise self.bad(value, name)
        if self.item is None:
            return list(value)
        return [self.item.check(v, _item_name(name, k)) for k, v in enumerate(value)]


@dataclass(frozen=True)
class PerAxis(Kind):
    """One number for the three bearing axes (alpha_b, beta_b, gamma_b), or three."""

    item: Kind = Number("any")

    @property
    def what(self) -> str:
        return f"{self.item.what}, or a list of three"

    def check(self, value, name: str) -> list[float]:
        values = value if isinstance(value, list) else [value] * 3
        if len(values) != 3:
            raise self.bad(value, name)
        return [self.item.check(v, name) for v in values]


@dataclass(frozen=True)
class IncreasingPair(Kind):
    """``[from, to]``, finite numbers with from < to."""

    what = "an increasing pair [from, to] of finite numbers"

    def check(self, value, name: str) -> list[float]:
        if not isinstance(value, (list, tuple)) or len(value) != 2 \
                or not all(map(is_finite_number, value)) or value[1] <= value[0]:
            raise self.bad(value, name)
        return [float(v) for v in value]


@dataclass(frozen=True)
class Rgb(Kind):
    """A colour ``[r, g, b]``, integers 0..255, as a tuple."""

    what = "[r, g, b] integers 0..255"

    def check(self, value, name: str) -> tuple[int, int, int]:
        if not isinstance(value, (list, tuple)) or len(value) != 3 or not all(
                isinstance(c, int) and not isinstance(c, bool) and 0 <= c <= 255
                for c in value):
            raise self.bad(value, name)
        return tuple(value)


@dataclass(frozen=True)
class AnyOf(Kind):
    """A value of the first of ``kinds`` that takes it (for instance a number or "auto")."""

    kinds: tuple[Kind, ...]

    @property
    def what(self) -> str:
        return " or ".join(k.what for k in self.kinds)

    def check(self, value, name: str):
        for kind in self.kinds:
            try:
                return kind.check(value, name)
            except InputError:
                continue
        raise self.bad(value, name)
