"""zenoh session helpers: peer mode on loopback (the default) or client to a router.

Settings come from ``config/bus.toml``, which holds every key with its value; a bus file
of a deployment (``--bus FILE``) holds only what it changes, over it. Command-line options
override single values.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path

from twin.errors import InputError
from twin.params import config_dir
from twin.tomlconfig import Choice, Flag, Integer, Kind, ListOf, Text, read_toml, validate_sections

BUS_SCHEMA = "multi-twin.bus.v1"
# the keys of a bus file and their types; the values live in config/bus.toml
SCHEMA: dict[str, dict[str, Kind]] = {
    "session": {"mode": Choice(("peer", "client")), "hub": Text(), "listen": ListOf(Text()),
                "connect": ListOf(Text()), "multicast_scouting": Flag(), "gossip": Flag()},
    "car": {"tower": Text(), "car": Text()},
    "bridge": {"bind": Text(), "max_datagram_bytes": Integer()},
}
_FIELD_PREFIX = {"bridge": "bridge_"}  # BusConfig's field of [bridge] bind is bridge_bind


@dataclass(frozen=True)
class BusConfig:
    """A bus file's settings (:data:`SCHEMA`; :func:`load_bus_config` makes one)."""

    mode: str
    hub: str
    listen: tuple[str, ...]
    connect: tuple[str, ...]
    multicast_scouting: bool
    gossip: bool
    tower: str
    car: str
    bridge_bind: str  # [bridge] bind: where twin bridge takes UDP datagrams
    bridge_max_datagram_bytes: int  # [bridge] max_datagram_bytes

    def with_hub(self, hub: str | None) -> BusConfig:
        return self if hub is None else replace(self, hub=hub)

    def zenoh_json(self, is_hub: bool) -> str:
        """The zenoh configuration: the hub listens on ``hub``; others connect to it."""
        if self.mode == "client":
            cfg = {"mode": "client", "connect": {"endpoints": [self.hub, *self.connect]}}
        else:
            listen = [self.hub] if is_hub else list(self.listen)
            connect = list(self.connect) if is_hub else [self.hub, *self.connect]
            cfg = {"mode": "peer", "listen": {"endpoints": listen},
                   "connect": {"endpoints": connect}}
        cfg["scouting"] = {"multicast": {"enabled": self.multicast_scouting},
                           "gossip": {"enabled": self.gossip}}
        return json.dumps(cfg)


def router_json(listen: str, multicast_scouting: bool = False) -> str:
    """A zenoh router that listens on ``listen`` (for clients on several machines)."""
    return json.dumps({"mode": "router", "listen": {"endpoints": [listen]},
                       "scouting": {"multicast": {"enabled": multicast_scouting},
                                    "gossip": {"enabled": True}}})


def load_bus_config(path: str | Path | None = None) -> BusConfig:
    """``config/bus.toml``, with the file ``path`` over it (only the keys it gives);
    unknown keys and wrong types are an :class:`InputError` naming the file and key."""
    default = config_dir() / "bus.toml"
    tables = validate_sections(_bus_tables(read_toml(default), default), SCHEMA,
                               str(default))
    if path is not None and Path(path).resolve() != default.resolve():
        for section, table in _bus_tables(read_toml(Path(path)), Path(path)).items():
            if section not in SCHEMA or not isinstance(table, dict):
                raise InputError(f"{path}: unknown key '{section}'")
            for key, value in table.items():
                if key not in SCHEMA[section]:
                    raise InputError(f"{path}: unknown key '{section}.{key}'")
                tables[section][key] = SCHEMA[section][key].check(
                    value, f"{path}: key '{section}.{key}'")
    values = {}
    for section, table in tables.items():
        for key, value in table.items():
            if isinstance(value, list):
                value = tuple(value)
            values[_FIELD_PREFIX.get(section, "") + key] = value
    return BusConfig(**values)


def _bus_tables(raw: dict, path: Path) -> dict:
    """The tables of a bus file, its schema line checked."""
    if raw.get("schema") != BUS_SCHEMA:
        raise InputError(f"{path}: key 'schema': expected {BUS_SCHEMA!r}")
    return {k: v for k, v in raw.items() if k != "schema"}


def open_session(cfg: BusConfig, is_hub: bool = False):
    """Open a zenoh session; a busy hub port gives a clear error."""
    import zenoh
    try:
        return zenoh.open(zenoh.Config.from_json5(cfg.zenoh_json(is_hub)))
    except Exception as exc:  # zenoh raises ZError with the reason in the text
        raise InputError(f"cannot open zenoh session ({cfg.mode}, hub {cfg.hub}): {exc}") \
            from None
