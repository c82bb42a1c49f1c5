"""The UDP bridge: SampleBatch datagrams in, batches on the bus out; every bad datagram
counted and logged, never a crash; the bind address from the settings or --bind."""

import logging
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from path_helpers import CAR, ENV, ROOT, cleanup, free_udp_port, hub_endpoint, twin

from twin.bus import wire
from twin.bus.keys import CarKeys
from twin.bus.session import load_bus_config, open_session
from twin.procs import wait_for

IMU, TRAVEL = wire.KIND_BY_NAME["imu"], wire.KIND_BY_NAME["travel"]


def datagram(stream="cabin", seq=0, n=10, kind=IMU, value=0.25):
    data = np.full((n, len(kind.channels)), value)
    return wire.encode(wire.Batch(kind, seq, 1_000_000 + seq * 10_000_000, 1_000_000, data,
                                  stream=stream))


def test_bad_datagrams_are_counted_and_logged_never_a_crash(caplog):
    """A bridge on a real zenoh session, a 600-byte limit: two good cabin batches go
    through; an oversize one, garbage, a truncated batch, an unknown stream, a batch of
    the wrong kind for its stream and one with a NaN are dropped, each counted, the first
    of each reason logged with its sender."""
    from twin.tower.bridge import Bridge
    session = open_session(load_bus_config().with_hub(hub_endpoint()), is_hub=True)
    bridge = Bridge(session, CarKeys("rottweil", "car1"), ("127.0.0.1", 0), 600)
    stop = threading.Event()
    th = threading.Thread(target=bridge.run, args=(stop,), daemon=True)
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    caplog.set_level(logging.WARNING, "twin.bridge")
    try:
        th.start()
        bad = [datagram(seq=1, n=20), b"\x00\x01 not a batch", datagram(seq=1)[:-9],
               datagram("roof", 1), datagram("cabin", 1, kind=TRAVEL),
               datagram("sledge", 0, value=np.nan)]
        assert len(datagram(seq=1, n=20)) > 600 >= len(datagram())
        for payload in (datagram(seq=0), *bad, datagram(seq=1)):
            sender.sendto(payload, bridge.address)
        wait_for(lambda: bridge.counts["published"] == 2, 10.0, "two batches published",
                 poll_s=0.01)
        assert th.is_alive()
    finally:
        stop.set()
        th.join(timeout=2)
        sender.close()
        bridge.close()
        session.close()
    report = bridge.report()
    assert report == {"published": 2, "lost": {}, "reordered": {}, "malformed": 5,
                      "oversize": 1}, report
    logged = [r.getMessage() for r in caplog.records if r.name == "twin.bridge"]
    assert len(logged) == 2, logged
    assert "(oversize)" in logged[0] and "more than 600 bytes" in logged[0]
    assert "(malformed)" in logged[1] and "127.0.0.1" in logged[1]


@pytest.mark.integration
def test_bridge_process_publishes_what_the_unit_sends_on_the_bind_address():
    """`twin bridge --bind 127.0.0.1:PORT`: a datagram sent there arrives on the cabin
    IMU's key, as a batch with the unit's sequence number, times and samples."""
    hub, port = hub_endpoint(), free_udp_port()
    br = None
    got, arrived = [], threading.Event()
    session = None
    try:
        br = twin("bridge", "--bind", f"127.0.0.1:{port}", "--hub", hub, "--json")
        br.wait_line(f"twin bridge: udp 127.0.0.1:{port} -> {CAR}")
        session = open_session(load_bus_config().with_hub(hub))

        def on(sample):
            got.append((str(sample.encoding), bytes(sample.payload.to_bytes())))
            arrived.set()
        sub = session.declare_subscriber(f"{CAR}/imu/cabin", on)
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        deadline = time.monotonic() + 20
        seq = 0
        while not arrived.wait(0.2):  # until the subscription reached the bridge
            assert time.monotonic() < deadline, br.stderr
            sender.sendto(datagram(seq=seq, value=0.5), ("127.0.0.1", port))
            seq += 1
        sender.close()
        sub.undeclare()
        br.interrupt()
        summary = br.json()
    finally:
        if session is not None:
            session.close()
        cleanup(br)
    encoding, payload = got[0]
    assert encoding == "application/protobuf;multi_twin.v2.SampleBatch"
    b = wire.decode(payload, IMU)
    assert b.t0_ns == 1_000_000 + b.seq * 10_000_000 and b.dt_ns == 1_000_000
    assert np.array_equal(b.data, np.full((10, 6), 0.5)) and b.stream == ""
    assert summary["published"] >= 1 and summary["malformed"] == 0


@pytest.mark.integration
@pytest.mark.parametrize("args, bus_extra, says", [
    (["--bind", "127.0.0.1"], "", "--bind: '127.0.0.1' is not HOST:PORT"),
    (["--bind", "no-such-host.invalid:9870"], "", "--bind: cannot resolve host"),
    ([], 'bind = "127.0.0.1:99999"\n', "[bridge] bind: '127.0.0.1:99999' is not HOST:PORT"),
    ([], "max_datagram_bytes = 0\n",
     "key 'bridge.max_datagram_bytes' = 0: expected an integer >= 1"),
    ([], "mtu = 1500\n", "unknown key 'bridge.mtu'"),
])
def test_bad_bind_settings_are_input_errors(tmp_path, args, bus_extra, says):
    """A bad address or limit, on the command line or in the settings: exit code 2 and
    a message that names the option or the key."""
    bus = tmp_path / "bus.toml"
    bus.write_text('schema = "multi-twin.bus.v1"\n[session]\nmulticast_scouting = false\n'
                   f'hub = "{hub_endpoint()}"\n[bridge]\n{bus_extra}')
    p = subprocess.run([sys.executable, "-m", "twin.cli", "bridge", "--bus", str(bus),
                        "--duration", "1", *args], cwd=ROOT, env=ENV, capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2, p.stderr
    assert says in p.stderr, p.stderr


def test_default_bind_is_loopback():
    """Nothing reaches the bridge from another host unless asked for."""
    from twin.tower.udp import parse_address
    assert parse_address(load_bus_config().bridge_bind, "[bridge] bind")[0] == "127.0.0.1"
    assert load_bus_config().bridge_max_datagram_bytes == 65507


def _ipv6_loopback() -> bool:
    try:
        with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as s:
            s.bind(("::1", 0))
        return True
    except OSError:
        return False


@pytest.mark.skipif(not _ipv6_loopback(), reason="no IPv6 loopback on this machine")
def test_bridge_binds_another_address_family_when_asked():
    """--bind [::1]:0: the bridge listens on IPv6 loopback and takes a batch there."""
    from twin.tower.bridge import Bridge
    from twin.tower.udp import parse_address
    session = open_session(load_bus_config().with_hub(hub_endpoint()), is_hub=True)
    bridge = Bridge(session, CarKeys("rottweil", "car1"), parse_address("[::1]:0", "--bind"),
                    65507)
    stop = threading.Event()
    th = threading.Thread(target=bridge.run, args=(stop,), daemon=True)
    th.start()
    host = bridge.address[0]
    try:
        with socket.socket(socket.AF_INET6, socket.SOCK_DGRAM) as sender:
            sender.sendto(datagram("travel", 0, n=1, kind=TRAVEL), bridge.address)
        wait_for(lambda: bridge.counts["published"] == 1, 10.0, "one batch published",
                 poll_s=0.01)
    finally:
        stop.set()
        th.join(timeout=2)
        bridge.close()
        session.close()
    assert host == "::1"
