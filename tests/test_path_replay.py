"""Replaying a recording reproduces the live run's twin output bit for bit.

A live run: emulator (the hub) -> zenoh -> ``twin live`` and ``twin record`` of
``multi/**`` and ``twin/**``. Then only ``multi/**`` of that file is replayed (the
replayer is the hub) into a fresh ``twin live``, and its ``twin/**`` output recorded.
The twin's output batches (prediction and residual) must match one to one: same sensor time t0, same
sample interval, same number of samples and identical float64 bytes. The header's
publish time (host clock at sending) differs by nature; the sequence numbers match here
too (both twins start at 0 and publish every output) but are not what is compared.
"""


import numpy as np
import pytest
from path_helpers import (
    CAR,
    OUTPUT,
    SENSOR_KEYS,
    batches,
    cleanup,
    hub_endpoint,
    live_run,
    twin,
)

pytestmark = pytest.mark.integration



def replay_run(tmp_path, live_file, speed=4):
    hub, out = hub_endpoint(), tmp_path / "replayed.mcap"
    rep = live = rec = None
    try:
        rep = twin("replay", live_file, "--hub", hub, "--keys", "multi/**", "--speed",
                   speed, "--wait", "30", "--json")
        rep.wait_line("waiting up to")  # the replayer's session is up, its keys declared
        rec = twin("record", out, "--hub", hub, "--keys", "twin/**", "--json")
        rec.wait_line("recording")  # before the twin: the replay starts when it subscribes
        live = twin("live", "--hub", hub, "--json")
        rsum = rep.json(timeout_s=90)
        live.interrupt()
        summary = live.json()
        rec.interrupt()
        rec.json()
    finally:
        cleanup(rep, live, rec)
    return out, summary, rsum


def test_replay_reproduces_twin_output_bit_for_bit(tmp_path):
    live_file, live_sum = live_run(tmp_path, seconds=10, speed=4)
    first = batches(live_file)
    for key in SENSOR_KEYS:  # the recording has the tower's stream from its first batch
        assert first[key][0].seq == 0 and len(first[key]) == 1000, key
    replayed_file, replay_sum, rsum = replay_run(tmp_path, live_file)
    assert rsum["published"] == {k: 1000 for k in SENSOR_KEYS}
    second = batches(replayed_file)
    report = []
    for key in [OUTPUT]:
        a, b = first[key], second[key]
        report.append(f"{key.rsplit('/', 3)[1]}: {len(a)} live, {len(b)} replayed batches")
        assert len(a) == len(b), report[-1]
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert (x.t0_ns, x.dt_ns, x.n) == (y.t0_ns, y.dt_ns, y.n), \
                f"{key} batch {i}: t0/dt/n {x.t0_ns, x.dt_ns, x.n} vs {y.t0_ns, y.dt_ns, y.n}"
            assert x.data.tobytes() == y.data.tobytes(), \
                f"{key} batch {i} (t0 {x.t0_ns}): max |diff| {np.abs(x.data - y.data).max()}"
        same_seq = [x.seq for x in a] == [y.seq for y in b]
        pub_diff = np.median([y.publish_ns - x.publish_ns
                              for x, y in zip(a, b, strict=True)]) * 1e-9
        report.append(f"  identical t0, n and data bytes; seq identical: {same_seq}; "
                      f"publish time differs (median {pub_diff:.1f} s later)")
    n = sum(x.n for x in first[OUTPUT])
    print(f"\nreplay bit for bit: {n} residual samples; " + "; ".join(report))
    for s in (live_sum, replay_sum):
        car = s["cars"][CAR]
        assert car["resets"] == 0 and not s["drops"]
        assert sum(car["bridged_samples"].values()) == 0
