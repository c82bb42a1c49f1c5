"""The twin's health messages in a recording: a JSON channel with a JSON Schema.

The live twin publishes one JSON object per car every ``health_period_s`` on
``twin/<tower>/<car>/health`` (:meth:`twin.live.runner.LiveTwin.health`). A recording
keeps each as one MCAP message, ``message_encoding`` ``json``, under the schema below
(encoding ``jsonschema``), so Foxglove and Lichtblick plot its numbers (``lag_s``,
``latency_p99_s``, ``outputs``) over time.
"""

from __future__ import annotations

import json

from twin.bus.keys import TWIN_ROOT

MESSAGE_ENCODING = "json"
SCHEMA_ENCODING = "jsonschema"
SCHEMA_NAME = "multi_twin.v2.Health"

_COUNTS = {"type": "object", "additionalProperties": {"type": "integer"}}
SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": SCHEMA_NAME,
    "description": "The live twin's health of one car (twin/<tower>/<car>/health).",
    "type": "object",
    "properties": {
        "car": {"type": "string", "description": "key base multi/<tower>/<car>"},
        "worker": {"type": ["string", "null"],
                   "description": "the twin worker that follows the car (twin live "
                                  "--worker), null for a twin that follows every car"},
        "params": {"type": "object", "description": "the parameter set the twin runs: "
                   "the server's version number (null: the worker's own file) and a digest "
                   "of the values",
                   "properties": {"version": {"type": ["integer", "null"]},
                                  "digest": {"type": "string"}}},
        "status": {"type": "string", "enum": ["running", "failed"]},
        "reason": {"type": ["string", "null"]},
        "failures": {"type": "integer"},
        "restarts": {"type": "integer"},
        "samples": {"type": "integer"},
        "outputs": {"type": "integer"},
        "latency_median_s": {"type": "number"},
        "latency_p99_s": {"type": "number"},
        "lag_s": {"type": "number"},
        "stale_s": {"type": "number"},
        "bridged_samples": _COUNTS,
        "late_batches": {"type": "integer"},
        "missing_batches": _COUNTS,
        "drops": {"type": "object", "additionalProperties": _COUNTS},
        "resets": {"type": "integer"},
    },
}


def is_health_key(key: str) -> bool:
    """``twin/<tower>/<car>/health`` (the only JSON key of the data path)."""
    parts = key.split("/")
    return len(parts) == 4 and parts[0] == TWIN_ROOT and parts[3] == "health"


def schema_bytes() -> bytes:
    return json.dumps(SCHEMA, indent=1).encode()


def parse(payload: bytes) -> dict:
    """The health object of a payload; ValueError saying what is wrong."""
    try:
        doc = json.loads(payload)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"not JSON ({exc})") from None
    if not isinstance(doc, dict):
        raise ValueError(f"a JSON {type(doc).__name__}, not an object")
    return doc
