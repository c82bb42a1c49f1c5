"""Recorder and replayer over real zenoh sessions on loopback, in separate processes.

Every process runs peer mode with multicast scouting off (config/bus.toml) on a free
loopback port picked per test; processes are killed in ``finally`` blocks.
"""

import json
import pickle
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from path_helpers import ENV, ROOT, Proc, cleanup, hub_endpoint, twin

from twin.bus import wire
from twin.bus.stream import DropLog, StreamGuard
from twin.record import mcap_io

pytestmark = pytest.mark.integration

CAR = "multi/rottweil/car1"
STREAMS = {f"{CAR}/imu/cabin": "imu", f"{CAR}/imu/sledge": "imu",
           f"{CAR}/actuator/1/state": "actuator_state",
           f"{CAR}/actuator/2/state": "actuator_state",
           "twin/rottweil/car1/output/imu/cabin": "twin_output"}

# The tower side: 5 streams at 1 kHz in batches of 10 (one message per stream every
# 10 ms) for DURATION s, once somebody subscribes; plus one malformed payload. It is the
# hub; it saves what it sent (key, payload, valid) to OUT.
PUBLISHER = r"""
import pickle, sys, time
import numpy as np
from twin.bus import wire
from twin.bus.session import load_bus_config, open_session
from twin.bus.stream import BatchPublisher
hub, out, duration_s = sys.argv[1], sys.argv[2], float(sys.argv[3])
streams = dict(s.split("=") for s in sys.argv[4:])
session = open_session(load_bus_config().with_hub(hub), is_hub=True)
pubs = {k: BatchPublisher(session, k, wire.KIND_BY_NAME[v]) for k, v in streams.items()}
deadline = time.monotonic() + 20
while not all(p.pub.matching_status.matching for p in pubs.values()):
    if time.monotonic() > deadline:
        sys.exit("no subscriber")
    time.sleep(0.01)
print("publishing", file=sys.stderr, flush=True)
rng = np.random.default_rng(0)
sent, t_start, k = [], time.perf_counter(), 0
while k * 0.01 < duration_s:
    time.sleep(max(0.0, t_start + k * 0.01 - time.perf_counter()))
    for key, p in pubs.items():
        if k == 40 and key.endswith("imu/sledge"):
            p.seq += 2  # two batches lost upstream: the recorder must count them
        data = rng.normal(size=(10, len(p.kind.channels)))
        sent.append((key, p.publish(1_000_000 + k * 10_000_000, 1_000_000, data), True))
    if k == 20:
        key, payload, _ = sent[-len(pubs)]
        bad = payload[:-9]  # truncated: the recorder must count it, not record it
        pubs[key].pub.put(bad)
        sent.append((key, bad, False))
    k += 1
time.sleep(0.3)
pickle.dump(sent, open(out, "wb"))
session.close()
"""

# The twin side of a replay: collect (key, payload, arrival perf_counter_ns) until N
# messages arrived or nothing came for 3 s.
SUBSCRIBER = r"""
import pickle, sys, threading, time
from twin.bus.session import load_bus_config, open_session
hub, out, n = sys.argv[1], sys.argv[2], int(sys.argv[3])
got, done = [], threading.Event()
def on(sample):
    got.append((str(sample.key_expr), sample.payload.to_bytes(), time.perf_counter_ns()))
    if len(got) >= n:
        done.set()
session = open_session(load_bus_config().with_hub(hub), is_hub=False)
sub = session.declare_subscriber("multi/**", on)
print("subscribed", file=sys.stderr, flush=True)
deadline = time.monotonic() + 40
last = 0
while not done.wait(0.2) and time.monotonic() < deadline:
    if got and len(got) == last and time.perf_counter_ns() - got[-1][2] > 3e9:
        break
    last = len(got)
sub.undeclare()
session.close()
pickle.dump(got, open(out, "wb"))
"""


def streams_args(prefix=""):
    return [f"{k}={v}" for k, v in STREAMS.items() if k.startswith(prefix)]


def test_recorder_writes_every_valid_batch_byte_identical(tmp_path):
    hub = hub_endpoint()
    out, sent_file = tmp_path / "run.mcap", tmp_path / "sent.pkl"
    pub = Proc(["-c", PUBLISHER, hub, str(sent_file), "1.0", *streams_args()], "publisher")
    rec = twin("record", out, "--hub", hub, "--json")
    try:
        rec.wait_line("recording")
        assert pub.p.wait(timeout=30) == 0, pub.stderr
        rec.interrupt()  # a clean stop finishes the file
        summary = rec.json(timeout_s=20)  # exit code 0 checked there
    finally:
        cleanup(pub, rec)
    sent = pickle.loads(sent_file.read_bytes())
    valid = [(k, p) for k, p, ok in sent if ok]
    assert summary["stopped_by"] == "signal"
    assert summary["messages"] == {k: 100 for k in STREAMS}
    assert summary["dropped"] == {f"{CAR}/imu/cabin": {"not recorded: truncated": 1},
                                  f"{CAR}/imu/sledge":
                                  {"missing before recording (sequence gap)": 2}}
    got = mcap_io.read_recording(out)
    assert not got.recovered
    recorded = [(m.key, m.data) for m in got.messages]
    for key in STREAMS:  # per key: every valid batch, in order, byte for byte
        assert [p for k, p in recorded if k == key] == [p for k, p in valid if k == key]
    # One subscription delivers in order across its keys; two subscriptions (multi/**,
    # twin/**) run their callbacks independently, so only the per-key order is fixed.
    assert [r for r in recorded if r[0].startswith("multi/")] == \
        [v for v in valid if v[0].startswith("multi/")]
    assert got.channel(f"{CAR}/imu/sledge").message_encoding == "protobuf"


def test_recorder_killed_loses_only_the_last_chunk(tmp_path):
    hub = hub_endpoint()
    out, sent_file = tmp_path / "run.mcap", tmp_path / "sent.pkl"
    pub = Proc(["-c", PUBLISHER, hub, str(sent_file), "3.5", *streams_args("multi/")],
               "publisher")
    rec = twin("record", out, "--hub", hub, "--keys", "multi/**")
    try:
        rec.wait_line("recording")
        pub.wait_line("publishing")
        time.sleep(2.5)
        kill_ns = time.time_ns()
        rec.p.send_signal(signal.SIGKILL)
        rec.p.wait(timeout=10)
        assert pub.p.wait(timeout=30) == 0
    finally:
        cleanup(pub, rec)
    sent = [(k, p) for k, p, ok in pickle.loads(sent_file.read_bytes())
            if ok and k.startswith("multi/")]
    got = mcap_io.read_recording(out)
    assert got.recovered and got.chunks >= 2
    pairs = [(m.key, m.data) for m in got.messages]
    i0 = sent.index(pairs[0])
    assert pairs == sent[i0:i0 + len(pairs)], "recovered messages must be a gap-free run"
    last_ns = max(m.publish_time_ns for m in got.messages)
    lost_s = (kill_ns - last_ns) * 1e-9
    # All but the last chunk: the chunk timer plus scheduling slack.
    print(f"\ncrash: {len(pairs)} messages recovered in {got.chunks} chunks; lost the "
          f"last {lost_s * 1e3:.0f} ms, {got.lost_bytes} torn bytes")
    assert 0 <= lost_s < mcap_io.FLUSH_INTERVAL_S + 0.35


def test_record_duration_without_traffic(tmp_path):
    out = tmp_path / "empty.mcap"
    r = subprocess.run([sys.executable, "-m", "twin.cli", "record", str(out), "--hub",
                        hub_endpoint(), "--duration", "0.3", "--json"],
                       cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=30)
    assert r.returncode == 1, r.stderr  # nothing received: said on stderr, exit status 1
    assert "twin record: received nothing on multi/** twin/**" in r.stderr
    d = json.loads(r.stdout)
    assert d["stopped_by"] == "duration" and d["total_messages"] == 0
    assert mcap_io.read_recording(out).messages == []


def make_recording(path, seconds=2.0, seed=5):
    """4 tower streams every 10 ms with 1 ms publish jitter; two run 3 ms later."""
    rng = np.random.default_rng(seed)
    w = mcap_io.RecordingWriter(path)
    keys = [k for k in STREAMS if k.startswith("multi/")]
    t_pub0 = time.time_ns()
    n = int(seconds / 0.01)
    for seq in range(n):
        for j, key in enumerate(keys):
            kind = wire.KIND_BY_NAME[STREAMS[key]]
            pub_ns = t_pub0 + seq * 10_000_000 + (j // 2) * 3_000_000 \
                + int(rng.uniform(0, 1e6))
            b = wire.Batch(kind, seq, 5_000_000 + seq * 10_000_000, 1_000_000,
                           rng.normal(size=(10, len(kind.channels))), pub_ns)
            w.add(key, b)
    w.close()
    return mcap_io.read_recording(path).messages


def run_replay(tmp_path, file, n_expected, *opts):
    hub = hub_endpoint()
    got_file = tmp_path / f"got{time.monotonic_ns()}.pkl"
    rep = twin("replay", file, "--hub", hub, "--wait", "20", "--json", *opts)
    sub = Proc(["-c", SUBSCRIBER, hub, str(got_file), str(n_expected)], "subscriber")
    try:
        summary = rep.json(timeout_s=40)  # exit code 0 checked there
        assert sub.p.wait(timeout=30) == 0, sub.stderr
    finally:
        cleanup(rep, sub)
    return summary, pickle.loads(got_file.read_bytes())


def timing_errors_ms(recorded, got, speed):
    """|arrival - due| per message after removing the median offset, in ms."""
    pub = np.array([m.publish_time_ns for m in recorded], dtype=float)
    arr = np.array([g[2] for g in got], dtype=float)
    off = arr - (pub - pub[0]) / speed
    return np.abs(off - np.median(off)) * 1e-6


def test_replay_same_bytes_same_order_original_timing(tmp_path):
    file = tmp_path / "r.mcap"
    recorded = make_recording(file)
    summary, got = run_replay(tmp_path, file, len(recorded))
    assert summary["timing_basis"] == "publish_time" and summary["passes"] == 1
    assert [(k, p) for k, p, _ in got] == [(m.key, m.data) for m in recorded]
    err = timing_errors_ms(recorded, got, 1.0)
    p50, p90, p99 = np.percentile(err, [50, 90, 99])
    print(f"\nreplay x1: timing error p50 {p50:.3f} ms, p90 {p90:.3f} ms, p99 {p99:.2f} ms,"
          f" max {err.max():.2f} ms over {len(err)} messages; replayer's own lateness "
          f"p50 {summary['late_p50_ms']} ms, p99 {summary['late_p99_ms']} ms")
    # Robust: two shared cores stall a process for tens of ms now and then (other
    # test runs), so the median is held tight and the tail loosely. Ignoring the
    # timing (all at once) or drifting would put the median near a second.
    assert p50 < 1.0 and np.mean(err < 5.0) > 0.75 and p99 < 200.0


def test_replay_speed_10_and_loop_rewrites_time(tmp_path):
    file = tmp_path / "r.mcap"
    recorded = make_recording(file)
    summary, got = run_replay(tmp_path, file, 2 * len(recorded), "--speed", "10",
                              "--passes", "2")
    n = len(recorded)
    assert summary["passes"] == 2 and len(got) == 2 * n
    # First pass: unchanged bytes. Speed: the pass takes a tenth of the recorded span.
    assert [p for _, p, _ in got[:n]] == [m.data for m in recorded]
    span_rec = (recorded[-1].publish_time_ns - recorded[0].publish_time_ns) * 1e-9
    span_got = (got[n - 1][2] - got[0][2]) * 1e-9
    print(f"\nreplay x10: {span_rec:.3f} s recorded in {span_got:.3f} s "
          f"(x{span_rec / span_got:.2f})")
    assert 8.0 < span_rec / span_got < 12.0
    err = timing_errors_ms(recorded, got[:n], 10.0)
    assert np.percentile(err, 50) < 1.0
    # Second pass: same samples, t0 and seq moved on, CRC valid, so a twin's guard
    # accepts both passes without "time backwards", duplicates or gaps.
    drops = DropLog()
    guards = {k: StreamGuard(k, drops) for k in STREAMS}
    for key, payload, _ in got:
        assert guards[key].check(payload) is not None
    assert drops.total() == 0
    a, b = wire.decode(got[0][1]), wire.decode(got[n][1])
    np.testing.assert_array_equal(a.data, b.data)
    assert b.t0_ns > wire.decode(got[n - 1][1]).t_end_ns and b.seq == 200


def test_replay_key_filter_and_empty_selection(tmp_path):
    file = tmp_path / "r.mcap"
    recorded = make_recording(file, seconds=0.3)
    keep = f"{CAR}/imu/*"
    summary, got = run_replay(tmp_path, file, 60, "--keys", keep, "--speed", "5")
    assert set(summary["published"]) == {f"{CAR}/imu/cabin", f"{CAR}/imu/sledge"}
    assert [(k, p) for k, p, _ in got] == [(m.key, m.data) for m in recorded
                                           if "/imu/" in m.key]
    r = subprocess.run([sys.executable, "-m", "twin.cli", "replay", str(file), "--keys",
                        "twin/**", "--wait", "0"], cwd=ROOT, env=ENV, capture_output=True,
                       text=True, timeout=30)
    assert r.returncode == 2 and "no messages on twin/**" in r.stderr


@pytest.mark.parametrize("opt", [["--speed", "0"], ["--passes", "0"]])
def test_replay_bad_options(tmp_path, opt):
    file = tmp_path / "r.mcap"
    make_recording(file, seconds=0.05)
    r = subprocess.run([sys.executable, "-m", "twin.cli", "replay", str(file), *opt],
                       cwd=ROOT, env=ENV, capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and len(r.stderr.strip().splitlines()) == 1, r.stderr
