"""Which browser origins may open the server's WebSockets (``/api/stream``).

A browser sends ``Origin`` with every WebSocket handshake and lets any page open one, so
the server decides: the page must come from the server's own address (the host and
port the connection arrived on; on a loopback address ``127.0.0.1``, ``localhost`` and
``::1`` are the same host) or from an origin listed in ``[http] allowed_origins`` of
``config/server.toml``. The address compared is the socket's, not the ``Host`` header,
which a page reached through DNS rebinding sets to its own name. A client that sends no
``Origin`` is not a browser page (a script, a test): it is let through, as the REST API
lets it through.
"""

from __future__ import annotations

from urllib.parse import urlsplit

from twin.errors import InputError

LOOPBACK = frozenset({"127.0.0.1", "localhost", "::1"})
DEFAULT_PORTS = {"http": 80, "https": 443}


def parse_origin(origin: str) -> tuple[str, str, int] | None:
    """``(scheme, host, port)`` of an origin (``scheme://host[:port]``), or None."""
    try:
        parts = urlsplit(origin.strip())
        port = parts.port
    except ValueError:
        return None
    scheme = parts.scheme.lower()
    host = (parts.hostname or "").lower()
    if scheme not in DEFAULT_PORTS or not host or parts.path not in ("", "/") \
            or parts.query or parts.username is not None:
        return None
    return scheme, host, port if port is not None else DEFAULT_PORTS[scheme]


def check_origins(origins: list, where: str) -> list[str]:
    """The configured origins, each ``http(s)://host[:port]``; else an InputError."""
    for origin in origins:
        if not isinstance(origin, str) or parse_origin(origin) is None:
            raise InputError(f"{where}: {origin!r} is not an origin "
                             f"('http://host:port' or 'https://host')")
    return list(origins)


def _same_host(a: str, b: str) -> bool:
    return a == b or (a in LOOPBACK and b in LOOPBACK)


def origin_allowed(origin: str | None, server: tuple | None, allowed: list[str]) -> bool:
    """May a page of ``origin`` open a WebSocket on the server socket ``server``
    (``(host, port)`` as ASGI's scope gives it)?"""
    if origin is None:
        return True  # not a browser page
    parsed = parse_origin(origin)
    if parsed is None:  # "null" (a file:// page, a sandboxed frame) or garbage
        return False
    _, host, port = parsed
    if server is not None and len(server) >= 2 and server[1] == port \
            and _same_host(host, str(server[0]).lower().strip("[]")):
        return True
    return any(parse_origin(a) == parsed for a in allowed)
