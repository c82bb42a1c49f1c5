"""Nothing lost or reordered at 1 kHz: emulator -> zenoh -> recorder, and through the
hardware path (emulator -> UDP frames -> bridge -> zenoh -> live twin -> recorder).

Separate processes over real zenoh sessions on loopback (see path_helpers).
"""

import json
import socket
import threading
import time

import numpy as np
import pytest
from path_helpers import (
    CAR,
    SENSOR_KEYS,
    batches,
    cleanup,
    free_udp_port,
    hub_endpoint,
    residual_series,
    series,
    twin,
)
from scipy import signal

from twin.bus import wire
from twin.bus.keys import CarKeys
from twin.sim.sledge_motion import LOOKAHEAD
from twin.tower.scenario import load_scenario


def check_contiguous(by_key, n_batches, n_samples=10):
    """Per key: n batches of n_samples, seq 0..n-1 in order, sensor times strictly
    increasing and without a gap (the next batch starts one interval after the last
    sample of the previous one). Returns the worst boundary error in ns."""
    assert sorted(by_key) == sorted(SENSOR_KEYS)
    worst = 0
    for key, bs in by_key.items():
        assert len(bs) == n_batches, f"{key}: {len(bs)} batches, sent {n_batches}"
        seq = np.array([b.seq for b in bs])
        assert (seq == np.arange(n_batches)).all(), \
            f"{key}: sequence not 0..{n_batches - 1} in order (first bad at " \
            f"{int(np.argmax(seq != np.arange(n_batches)))})"
        assert all(b.n == n_samples for b in bs), f"{key}: a batch without {n_samples}"
        dt = bs[0].dt_ns
        assert all(b.dt_ns == dt for b in bs)
        t0 = np.array([b.t0_ns for b in bs], dtype=np.int64)
        t_end = np.array([b.t_end_ns for b in bs], dtype=np.int64)
        step = t0[1:] - t_end[:-1]  # one sample interval if nothing is missing
        assert (step > 0).all(), f"{key}: sensor time not strictly increasing"
        err = np.abs(step - dt)
        assert err.max() < dt // 2, f"{key}: a gap of {step.max()} ns between batches"
        worst = max(worst, int(err.max()))
    return worst


@pytest.mark.integration
def test_nothing_lost_or_reordered_60s_at_1khz_5_streams(tmp_path):
    """60 s of sensor data (5 streams x 6000 batches x 10 samples) at --speed 3, about
    20 s wall, recorded to MCAP: every batch there, in order, no gap in sensor time."""
    hub, out = hub_endpoint(), tmp_path / "run.mcap"
    em = rec = None
    try:
        em = twin("emulate", "--hub", hub, "--duration", "60", "--speed", "3",
                  "--wait", "30", "--json")
        em.wait_line("twin emulate:")  # the hub listens: the recorder connects at once
        rec = twin("record", out, "--hub", hub, "--keys", "multi/**", "--json")
        em.wait_line("subscribers ready")
        summary = em.json(timeout_s=90)
        time.sleep(0.5)
        rec.interrupt()
        rsum = rec.json()
    finally:
        cleanup(em, rec)
    assert summary["blocks"] == 6000 and summary["dropped_by_bridge"] == 0
    assert rsum["messages"] == {k: 6000 for k in SENSOR_KEYS} and not rsum["dropped"]
    worst = check_contiguous(batches(out), 6000)
    print(f"\n60 s at 1 kHz, 5 streams: 6000 batches x 10 samples on each of 5 keys recorded, "
          f"0 lost, 0 reordered (emulator wall {summary['wall_s']:.1f} s, worst batch "
          f"boundary rounding {worst} ns)")


@pytest.mark.integration
def test_whole_hardware_path_with_the_live_twin(tmp_path):
    """emulator --udp -> twin bridge (the hub) -> zenoh -> twin live -> zenoh -> recorder,
    10 s of data at --speed 2: the bridge reports 0 lost and 0 reordered datagrams on
    loopback, every frame arrives as a batch, and the twin's prediction follows the
    emulator's cabin IMU: in the vibration band (above 0.5 Hz, after the first 3 s, while
    the car rides) the residual stays within three times the IMU's noise on every axis,
    and on z, where the ride shakes the car most, under half the measured vibration."""
    hub, out, port = hub_endpoint(), tmp_path / "hw.mcap", free_udp_port()
    br = rec = em = live = None
    try:
        br = twin("bridge", "--bind", f"127.0.0.1:{port}", "--hub", hub, "--json")
        br.wait_line("twin bridge:")
        rec = twin("record", out, "--hub", hub, "--keys", "multi/**", "twin/*/*/output/**",
                   "--json")
        rec.wait_line("recording")
        # the recorder, the only subscriber yet, has reached the bridge: it sees every frame
        br.wait_line("every stream has a subscriber")
        live = twin("live", "--hub", hub, "--json")
        live.wait_line("twin live:")
        em = twin("emulate", "--hub", hub, "--udp", port, "--join", "--duration", "10",
                  "--speed", "2", "--json")
        summary = em.json(timeout_s=60)
        time.sleep(1.0)
        br.interrupt()
        bsum = br.json()
        live.interrupt()
        live.json()
        rec.interrupt()
        rsum = rec.json()
    finally:
        cleanup(em, br, rec, live)
    print(f"\nhardware path: bridge published {bsum['published']}, lost {bsum['lost']}, "
          f"reordered {bsum['reordered']}, malformed {bsum['malformed']}")
    assert summary["blocks"] == 1000
    assert bsum["published"] == 5000 and bsum["malformed"] == 0
    assert sum(bsum["lost"].values()) == 0 and sum(bsum["reordered"].values()) == 0
    assert {k: rsum["messages"][k] for k in SENSOR_KEYS} == {k: 1000 for k in SENSOR_KEYS}
    recorded = batches(out)
    check_contiguous({k: v for k, v in recorded.items() if k in SENSOR_KEYS}, 1000)
    t_m, measured = series(recorded[f"{CAR}/imu/cabin"])
    t_r, residual = residual_series(recorded)
    assert len(t_r) == 10_000 - LOOKAHEAD
    band = signal.butter(2, 0.5, "highpass", fs=1000.0, output="sos")
    keep = slice(3000, len(t_r))
    meas = signal.sosfiltfilt(band, measured[:len(t_r), :3], axis=0)[keep].std(axis=0)
    resid = signal.sosfiltfilt(band, residual[:, :3], axis=0)[keep].std(axis=0)
    print(f"  vibration band rms: measured {meas.round(4)}, residual {resid.round(4)} m/s^2")
    noise = load_scenario()["sensors"]["accel_noise_m_s2"]
    assert np.array_equal(t_m[:len(t_r)], t_r)
    assert (resid < 3 * noise).all() and resid[2] < 0.5 * meas[2]


class FakeSession:
    """Enough of a zenoh session for a Bridge: publishers that keep what they put."""

    def __init__(self):
        self.put: list[tuple[str, bytes]] = []
        self.tokens: list[str] = []  # liveliness tokens declared (a car's announcement)

    def liveliness(self):
        session = self

        class Liveliness:
            def declare_token(self, key):
                session.tokens.append(str(key))

                class Token:
                    def undeclare(self):
                        session.tokens.remove(str(key))
                return Token()
        return Liveliness()

    def declare_publisher(self, key, **_):
        session = self

        class Pub:
            def put(self, payload, attachment=None):  # a BatchPublisher's source id
                session.put.append((key, bytes(payload)))

            def undeclare(self):
                pass
        return Pub()


def test_bridge_counts_lost_and_reordered_datagrams(monkeypatch):
    """Crafted batches to a Bridge's UDP socket: cabin 0, 1, 3 (2 lost), 2 (late:
    reordered, dropped), 4; sledge 0, 1; one garbage datagram. The bus sequence follows
    the frames, so the twin sees the gap too."""
    import twin.bus.stream as stream_mod
    monkeypatch.setattr(stream_mod.BatchPublisher, "__init__", _fake_pub_init)
    session = FakeSession()
    from twin.tower.bridge import Bridge
    bridge = Bridge(session, CarKeys("rottweil", "car1"))
    assert session.tokens == [CAR]  # the car announced for the twin workers
    stop = threading.Event()
    th = threading.Thread(target=bridge.run, args=(stop,), daemon=True)
    th.start()
    sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        def frame(stream, seq):
            data = np.full((10, 6), float(seq))
            return wire.encode(wire.Batch(wire.KIND_BY_NAME["imu"], seq,
                                          1_000_000 + seq * 10_000_000, 1_000_000, data,
                                          stream=stream))
        for seq in (0, 1, 3, 2, 4):
            sender.sendto(frame("cabin", seq), bridge.address)
            time.sleep(0.02)  # loopback keeps the order we send
        for seq in (0, 1):
            sender.sendto(frame("sledge", seq), bridge.address)
        sender.sendto(b"not a frame", bridge.address)
        deadline = time.monotonic() + 10
        while bridge.counts["published"] < 6 or not bridge.counts["malformed"]:
            assert time.monotonic() < deadline, dict(bridge.counts)
            time.sleep(0.01)
    finally:
        stop.set()
        th.join(timeout=2)
        sender.close()
        bridge.sock.close()
    report = bridge.report()
    assert report == {"published": 6, "lost": {"cabin": 1}, "reordered": {"cabin": 1},
                      "malformed": 1, "oversize": 0}, report
    cabin = [wire.decode(p) for k, p in session.put if k == f"{CAR}/imu/cabin"]
    assert [b.seq for b in cabin] == [0, 1, 3, 4]
    assert json.dumps(report)  # reportable as the CLI's --json


def _fake_pub_init(self, session, key, kind, block=True):
    self.key, self.kind, self.seq, self.source = key, kind, 0, b"\0" * 8
    self.pub = session.declare_publisher(key)


if __name__ == "__main__":
    pytest.main([__file__, "-s"])
