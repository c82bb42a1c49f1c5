"""Bad input on the bus: counted, logged once, dropped or bridged; the twin keeps
running and the recorder next to it loses nothing.

A separate process plays the tower of car ``multi/rottweil/car2``: 3 s of the demo
plant's sensor data (computed offline first) published in real time on the car's five
keys, with faults mixed in, each twice:

    cabin      a truncated copy of a batch (extra message), then a duplicate batch
    sledge     an oversized copy (16 extra bytes; then one past the size limit), and
               one batch never sent (a gap of one sequence number)
    actuator1  a batch with schema version 2
    actuator2  a batch with a NaN; then the drive stops reporting for 0.5 s
    travel     a batch whose sensor time goes 50 ms backwards

``twin live`` (following multi/*/*) and ``twin record`` (multi/** and twin/**) run
meanwhile. Checked: the twin's health counts every fault by key and reason, its
stderr has exactly one line per key and reason, the bridged samples and missing
batches show the gap and the stopped drive, its residual stream runs on without a
hole to the end, and the recording holds every valid batch sent, byte for byte, in order.
"""

import pickle
import time

import numpy as np
import pytest
from path_helpers import Proc, cleanup, hub_endpoint, series, twin

from twin.bus import wire
from twin.bus.session import load_bus_config, open_session
from twin.procs import wait_for
from twin.record import mcap_io
from twin.sim.sledge_motion import LOOKAHEAD

pytestmark = pytest.mark.integration

CAR2 = "multi/rottweil/car2"

INJECTOR = r"""
import os, pickle, struct, sys, time, warnings, zlib
import numpy as np
from twin import params as pm
from twin.bus import wire
from twin.bus.keys import CarKeys
from twin.bus.session import load_bus_config, open_session
from twin.bus.stream import BatchPublisher
from twin.tower.emulator import Emulator, block_streams, stream_keys
from twin.tower.scenario import load_scenario
hub, out, n_blocks, go = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
params = pm.load()
em = Emulator(load_scenario(), params=params)
blocks = [em.step_block() for _ in range(n_blocks)]
keys = stream_keys(CarKeys("rottweil", "car2"))
session = open_session(load_bus_config().with_hub(hub), is_hub=True)
pubs = {name: BatchPublisher(session, key, wire.STREAM_KIND[name]) for name, key in keys.items()}
print("listening", file=sys.stderr, flush=True)
deadline = time.monotonic() + 60
# the test writes ``go`` once the twin and the recorder both say they are subscribed
while not (all(p.pub.matching_status.matching for p in pubs.values())
           and len(list(session.info.peers_zid())) >= 2 and os.path.exists(go)):
    if time.monotonic() > deadline:
        sys.exit("no subscribers")
    time.sleep(0.02)
time.sleep(0.3)
print("publishing", file=sys.stderr, flush=True)
sent = []
def put(name, payload, valid):
    pubs[name].pub.put(payload)
    sent.append((keys[name], payload, valid))
def recrc(buf):
    buf = bytearray(buf)
    struct.pack_into("<I", buf, len(buf) - 4, zlib.crc32(bytes(buf[:-4])))
    return bytes(buf)
t_start = time.perf_counter()
for k, b in enumerate(blocks):
    time.sleep(max(0.0, t_start + k * 0.01 - time.perf_counter()))
    for name, data in block_streams(b).items():
        if name == "sledge" and k == 110:          # never sent: a gap in the sequence
            pubs[name].seq += 1
            continue
        if name == "actuator2" and 150 <= k < 200:  # the drive stops reporting
            continue
        p = pubs[name]
        good = wire.encode(wire.Batch(p.kind, p.seq, b.t0_ns, b.dt_ns, data, time.time_ns()))
        put(name, good, True)
        p.seq += 1
        if name == "cabin" and k in (50, 51):
            put(name, good[:-9], False)                        # truncated
        if name == "cabin" and k in (100, 101):
            put(name, good, True)                              # duplicate
        if name == "sledge" and k == 60:
            put(name, good + bytes(16), False)                 # oversized
        if name == "sledge" and k == 61:
            put(name, good + bytes(wire.MAX_PAYLOAD_BYTES), False)  # past the limit
        if name == "actuator1" and k in (70, 71):
            v1 = wire.V1_HEADER.pack(wire.MAGIC, 2, p.kind.code, data.shape[1], len(data),
                                     p.seq - 1, b.t0_ns, b.dt_ns, 0) + data.tobytes()
            put(name, recrc(v1 + bytes(4)), False)  # the MTWB layout's unknown version 2
        if name == "actuator2" and k in (80, 81):
            bad = data.copy()
            bad[3, 1] = np.nan
            put(name, wire.encode(wire.Batch(p.kind, p.seq, b.t0_ns + 10 * b.dt_ns,
                                             b.dt_ns, bad, time.time_ns())), False)  # NaN
        if name == "travel" and k in (90, 91):
            back = wire.Batch(p.kind, p.seq, b.t0_ns - 50 * b.dt_ns, b.dt_ns, data,
                              time.time_ns())
            put(name, wire.encode(back), True)                 # time backwards
time.sleep(0.3)
pickle.dump(sent, open(out, "wb"))
print("done", file=sys.stderr, flush=True)
session.close()
"""

class ResidualWatch:
    """The arrival times of the twin's residual batches on one key, seen from a zenoh
    session of the test's own."""

    def __init__(self, hub: str, key: str):
        self.hub, self.key, self.arrivals = hub, key, []

    def __enter__(self):
        self.session = open_session(load_bus_config().with_hub(self.hub))
        self.sub = self.session.declare_subscriber(
            self.key, lambda _: self.arrivals.append(time.monotonic()))
        return self

    def __exit__(self, *exc):
        self.sub.undeclare()
        self.session.close()

    def quiet(self, quiet_s: float) -> bool:
        """No batch has come for ``quiet_s`` (after one at least)."""
        return bool(self.arrivals) and time.monotonic() - self.arrivals[-1] > quiet_s


EXPECTED_DROPS = {
    f"{CAR2}/imu/cabin": {"malformed (truncated)": 2, "duplicate": 2},
    f"{CAR2}/imu/sledge": {"malformed (oversized)": 2, "gap": 1},
    f"{CAR2}/actuator/1/state": {"malformed (schema version)": 2},
    f"{CAR2}/actuator/2/state": {"malformed (non-finite)": 2},
    f"{CAR2}/travel": {"time backwards": 2},
}


def test_bad_input_counted_logged_once_twin_runs_on_nothing_recorded_lost(tmp_path):
    hub, sent_file, out = hub_endpoint(), tmp_path / "sent.pkl", tmp_path / "bad.mcap"
    go = tmp_path / "go"
    inj = live = rec = None
    n_blocks = 300
    try:
        inj = Proc(["-c", INJECTOR, hub, sent_file, n_blocks, go], name="injector")
        inj.wait_line("listening", timeout_s=60)  # after the plant's 3 s are computed
        live = twin("live", "--hub", hub, "--json")
        rec = twin("record", out, "--hub", hub, "--json")
        live.wait_line("twin live: following", timeout_s=60)
        rec.wait_line("twin record: recording", timeout_s=60)
        go.write_text("go")
        inj.wait_line("publishing", timeout_s=40)
        # subscribed only now: a subscriber earlier would count as one of the injector's
        with ResidualWatch(hub, "twin/rottweil/car2/output/imu/cabin") as watch:
            inj.finish(timeout_s=40)
            wait_for(lambda: watch.quiet(1.0), 30,
                     "the twin to work its queue off (its residual quiet for 1 s)", poll_s=0.05)
        assert live.p.poll() is None, "the twin died:\n" + live.stderr
        live.interrupt()
        summary = live.json()
        rec.interrupt()
        rsum = rec.json()
    finally:
        cleanup(inj, live, rec)
    health = summary["cars"][CAR2]
    print(f"\nbad input: twin drops {health['drops']}; bridged {health['bridged_samples']};"
          f" missing batches {health['missing_batches']}; recorder dropped "
          f"{rsum['dropped']}")
    # counted by key and reason, in the health figures
    assert health["drops"] == EXPECTED_DROPS
    assert health["missing_batches"][f"{CAR2}/imu/sledge"] == 1
    assert sum(health["missing_batches"].values()) == 1
    bridged = health["bridged_samples"]
    assert bridged["sledge"] == 10  # the one batch that never came
    assert 450 <= bridged["actuator2"] <= 500  # 0.5 s stopped, less what arrived late
    assert bridged["cabin"] == bridged["actuator1"] == bridged["travel"] == 0
    assert health["resets"] == 0
    # logged once per key and reason, saying what and where
    lines = [line for _, line in live.lines if "counting further ones silently" in line]
    for key, reasons in EXPECTED_DROPS.items():
        for reason in reasons:
            hits = [line for line in lines if f"{key}: {reason}" in line]
            assert len(hits) == 1, (key, reason, live.stderr)
    assert len(lines) == sum(len(r) for r in EXPECTED_DROPS.values()), live.stderr
    # the twin kept running: its residual covers the whole run without a hole
    rec_file = mcap_io.read_recording(out)
    resid = [wire.decode(m.data) for m in rec_file.messages
             if m.key == "twin/rottweil/car2/output/imu/cabin"]
    t, r = series(resid)
    assert np.isfinite(r).all() and (np.diff(t) > 0).all()
    assert np.diff(t).max() < 1.5 * resid[0].dt_ns
    assert len(t) >= n_blocks * 10 - LOOKAHEAD - 40  # all but the look-ahead and jitter wait
    # the recorder lost nothing already recorded: every valid batch, in order, bytes equal
    sent = pickle.loads(sent_file.read_bytes())
    got = [(m.key, m.data) for m in rec_file.messages if m.key.startswith("multi/")]
    for key in EXPECTED_DROPS:
        assert [p for k, p in got if k == key] == [p for k, p, ok in sent if ok and k == key]
    n_bad = sum(not ok for *_, ok in sent)
    assert sum(n for k, v in rsum["dropped"].items() if k.startswith("multi/")
               for reason, n in v.items() if reason.startswith("not recorded")) == n_bad == 8
    # the batch never sent is no bad message, but the recorder says it is missing
    assert rsum["dropped"][f"{CAR2}/imu/sledge"]["missing before recording (sequence gap)"] == 1
