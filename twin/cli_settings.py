"""Settings of the command line's own messages, read from ``config/cli.toml``."""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from twin.errors import InputError
from twin.params import config_dir
from twin.tomlconfig import Integer, Kind, Number, read_toml, validate_sections

SCHEMA_NAME = "multi-twin.cli.v1"
SCHEMA: dict[str, dict[str, Kind]] = {
    "progress": {"interval_s": Number()},
    "bus": {"no_data_warning_s": Number()},
    "compute": {"blas_threads": Integer()},
}


def default_path() -> Path:
    return config_dir() / "cli.toml"


def load_cli_settings(path: str | Path | None = None) -> dict:
    """``{section: {key: value}}`` of ``config/cli.toml`` (or ``path``), validated."""
    return _load(str(path or default_path()))


@lru_cache(maxsize=4)
def _load(where: str) -> dict:
    raw = read_toml(where)
    if raw.get("schema") != SCHEMA_NAME:
        raise InputError(f"{where}: key 'schema': expected {SCHEMA_NAME!r}")
    return validate_sections(raw, SCHEMA, where, extra_top_level=("schema",))
