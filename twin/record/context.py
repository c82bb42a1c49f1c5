"""What a recording carries about its run: the parameter set and the scenario.

Both go into the MCAP file as attachments (TOML, media type :data:`TOML_MEDIA_TYPE`:
``params.toml`` the parameter set in force, ``scenario.toml`` the embedded emulator's
scenario with its bases merged) and as a metadata record naming them
(:data:`CONTEXT_METADATA`), so a viewer lists them and ``twin`` reads them back with
:func:`twin.params.from_tree` and :func:`tomllib.loads`.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

TOML_MEDIA_TYPE = "application/toml"
PARAMS_ATTACHMENT = "params.toml"
SCENARIO_ATTACHMENT = "scenario.toml"
CONTEXT_METADATA = "multi-twin.context"


@dataclass(frozen=True)
class Attachment:
    name: str
    media_type: str
    data: bytes


def toml_text(tree: dict) -> str:
    """A TOML document of a tree of tables, numbers, strings, booleans and arrays
    (what :func:`tomllib.loads` gives back unchanged)."""
    lines: list[str] = []
    _table(tree, [], lines)
    return "\n".join(lines).lstrip("\n") + "\n"


def _table(tree: dict, path: list[str], lines: list[str]) -> None:
    scalars = {k: v for k, v in tree.items() if not isinstance(v, dict)}
    tables = {k: v for k, v in tree.items() if isinstance(v, dict)}
    if path and (scalars or not tables):
        lines.append(f"\n[{'.'.join(_key(p) for p in path)}]")
    lines += [f"{_key(k)} = {_value(v)}" for k, v in scalars.items()]
    for k, v in tables.items():
        _table(v, [*path, k], lines)


def _key(k: str) -> str:
    return k if k and all(c.isalnum() or c in "_-" for c in k) else json.dumps(k)


def _value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return repr(v) if math.isfinite(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{_key(k)} = {_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"no TOML value for {type(v).__name__}")


def params_attachment(params) -> Attachment:
    """The parameter set (:class:`twin.params.Params`) as ``params.toml``."""
    return Attachment(PARAMS_ATTACHMENT, TOML_MEDIA_TYPE, toml_text(params.to_tree()).encode())


def scenario_attachment(scenario) -> Attachment:
    """A scenario (:class:`twin.tower.scenario.Scenario`), bases merged, as
    ``scenario.toml`` in the scenario file format."""
    from twin.tower.scenario import SCENARIO_SCHEMA
    tree = {"schema": SCENARIO_SCHEMA, "name": scenario.name, "seed": scenario.seed,
            **scenario.values,
            "effects": scenario.effects}
    return Attachment(SCENARIO_ATTACHMENT, TOML_MEDIA_TYPE, toml_text(tree).encode())


def run_attachments(params, scenario: str | None = None) -> list[Attachment]:
    """The attachments of a recording of a run on ``params`` (and the tower emulator's
    ``scenario``, a name or a path, if one runs)."""
    out = [params_attachment(params)]
    if scenario:
        from twin.tower.scenario import load_scenario
        out.append(scenario_attachment(load_scenario(scenario)))
    return out
