"""Sensor batches as the data-acquisition unit sends them: UDP datagrams to the bridge.

Every datagram is exactly one ``multi_twin.v2.SampleBatch``, the bus's own message
(:mod:`twin.bus.wire`, ``twin/schemas/multi_twin/v2/batch.proto``), with its ``stream``
field naming which of the car's sensor streams it is ("cabin", "sledge", "actuator1",
"actuator2", "travel") and its sequence number counting that stream's datagrams. A
datagram is at most ``[bridge] max_datagram_bytes`` long (``config/bus.toml``); a
10-sample batch of six channels is about 530 bytes.

The bridge listens where ``[bridge] bind`` (or ``twin bridge --bind HOST:PORT``) says:
127.0.0.1 unless told otherwise, since anything that reaches the port can feed the
twin with sensor data.
"""

from __future__ import annotations

import socket

from twin.errors import InputError

RECEIVE_BUFFER_BYTES = 4 << 20  # bursts of a few thousand datagrams while the bridge waits
UDP_MAX_PAYLOAD_BYTES = 65535 - 8  # the UDP length field less its header (IPv6 allows it)


def parse_address(text: str, where: str) -> tuple[str, int]:
    """``HOST:PORT`` (an IPv6 host in brackets, ``[::1]:9870``) -> (host, port); an
    :class:`InputError` naming ``where`` (the option or the config key) when it is not."""
    host, sep, port_text = str(text).rpartition(":")
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not sep or not host or not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise InputError(f"{where}: {text!r} is not HOST:PORT (a port 0..65535, e.g. "
                         f"127.0.0.1:9870 or [::1]:9870)")
    return host, int(port_text)


def resolve(host: str, port: int, where: str):
    """(address family, socket address) of ``host``:``port`` for a datagram socket."""
    try:
        family, _, _, _, addr = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM)[0]
    except socket.gaierror as exc:
        raise InputError(f"{where}: cannot resolve host {host!r} ({exc.strerror})") from None
    return family, addr


def listening_socket(host: str, port: int, where: str) -> socket.socket:
    """A datagram socket bound to ``host``:``port``, with a receive buffer for bursts."""
    family, addr = resolve(host, port, where)
    sock = socket.socket(family, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
    try:
        sock.bind(addr)
    except OSError as exc:
        sock.close()
        raise InputError(f"{where}: cannot listen on {host}:{port} ({exc.strerror})") from None
    return sock


def sending_socket(host: str, port: int, where: str) -> tuple[socket.socket, tuple]:
    """A datagram socket for sending to ``host``:``port``, and the address to send to."""
    family, addr = resolve(host, port, where)
    return socket.socket(family, socket.SOCK_DGRAM), addr


def check_datagram_limit(max_bytes, where: str) -> int:
    """The configured datagram limit, checked: an integer 1..65527."""
    if isinstance(max_bytes, bool) or not isinstance(max_bytes, int) \
            or not 0 < max_bytes <= UDP_MAX_PAYLOAD_BYTES:
        raise InputError(f"{where}: {max_bytes!r}, need an integer number of bytes "
                         f"1..{UDP_MAX_PAYLOAD_BYTES}")
    return max_bytes
