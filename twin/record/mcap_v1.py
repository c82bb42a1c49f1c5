"""Recording format v1 (before the per-sample protobuf channels), read for compatibility.

A v1 channel carries whole bus batches: ``message_encoding``
``application/octet-stream;multi.<kind>.v1``, a ``multi-twin.batch-layout+json``
schema, each message the wire batch's bytes as received (``log_time`` the sensor time of
its first sample, ``publish_time`` the batch header's), in small uncompressed chunks.
:func:`twin.bus.wire.decode` still reads those payloads, so a v1 message becomes a
:class:`twin.record.mcap_read.Message` whose batch is decoded from them.
"""

from __future__ import annotations

import struct

SCHEMA_ENCODING = "multi-twin.batch-layout+json"
_OP_CHUNK, _OP_MESSAGE = 0x06, 0x05


def is_v1_channel(message_encoding: str, schema_encoding: str) -> bool:
    """A channel of whole wire batches (v1)."""
    return schema_encoding == SCHEMA_ENCODING or \
        message_encoding.startswith("application/octet-stream;multi.")


def torn_messages(raw: bytes, pos: int) -> int:
    """Complete message records inside a torn uncompressed chunk starting at ``pos`` (v1
    wrote uncompressed chunks; a torn compressed one cannot be walked: 0)."""
    try:
        op, _ = struct.unpack_from("<BQ", raw, pos)
        if op != _OP_CHUNK:
            return 0
        p = pos + 9 + 8 + 8 + 8 + 4
        (clen,) = struct.unpack_from("<I", raw, p)
        if raw[p + 4:p + 4 + clen] != b"":
            return 0
        p += 4 + clen + 8
        n = 0
        while p + 9 <= len(raw):
            op, length = struct.unpack_from("<BQ", raw, p)
            if p + 9 + length > len(raw):
                break
            n += op == _OP_MESSAGE
            p += 9 + length
        return n
    except struct.error:
        return 0
