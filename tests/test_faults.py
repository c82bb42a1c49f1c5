"""Fault injection against real processes (issue 14, item 6), through the cases of
``twin bench faults`` (twin/server/fault_bench.py): every process a real ``python -m
twin.cli ...`` on loopback, multicast scouting off; the live, recorder and router cases
as zenoh clients of a ``twin router``. Each asserts recovery within the bound of
``[fault_bench]`` (config/server.toml), that what was lost is counted and reported, and
that nothing already recorded (buffered, stored) is lost.

Two faults the suite found are also shown without processes, on a LiveTwin fed by hand:

- a restarted publisher seen late: an emulator killed soon after its start and
  restarted, found again by the subscriber only seconds later, sends sequence numbers
  past the dead one's last; by the numbers a gap, its clock (started again) reads as a
  continuation, and its batches were "far ahead" of the twin's buffer for ever (health
  degraded for ever). Now every BatchPublisher sends a source id of its own
  (twin.bus.stream.seq_gap: another id is a restart);
- data that resume after a break longer than the twin's buffer bridges (a router
  restart): every later batch was "far ahead", the twin published nothing again.
"""

from __future__ import annotations

import numpy as np
import pytest

from twin.bus import wire
from twin.bus.keys import CarKeys
from twin.bus.stream import new_source_id, seq_gap
from twin.server import fault_bench as fb

S = fb.bench_settings()


# ---- without processes: the two bugs -----------------------------------------------------

class _FakeSession:
    """What LiveTwin needs of a zenoh session, nothing sent anywhere."""

    class _Entity:
        def put(self, *_a, **_k):
            pass

        def undeclare(self):
            pass

        def try_recv(self):  # a subscription on which nothing arrives
            return None

    def declare_subscriber(self, *_a, **_k):
        return self._Entity()

    def declare_publisher(self, *_a, **_k):
        return self._Entity()


STREAMS = {"cabin": ("imu/cabin", "imu", [0, 0, 9.81, 0, 0, 0]),
           "sledge": ("imu/sledge", "imu", [0, 0, 9.81, 0, 0, 0]),
           "actuator1": ("actuator/1/state", "actuator_state", [0] * 5),
           "actuator2": ("actuator/2/state", "actuator_state", [0] * 5),
           "travel": ("travel", "travel", [0] * 3)}
DT_NS, N = 1_000_000, 10  # 1 kHz, 10 samples a batch


@pytest.fixture
def live():

    from twin import params as params_mod
    from twin.live.runner import LiveTwin
    twin = LiveTwin(_FakeSession(), params=params_mod.load())
    yield twin
    twin.close(drain_s=0.5)


def feed(live, seqs, source: bytes) -> None:
    """Batches ``seqs`` of every stream of one car, sensor time seq * 10 ms (a clock that
    starts with the sequence, as the emulator's does)."""
    keys = CarKeys("rottweil", "car1")
    for seq in seqs:
        for stream, (path, kind, row) in STREAMS.items():
            data = np.tile(np.array(row, float), (N, 1))
            payload = wire.encode(wire.Batch(wire.KIND_BY_NAME[kind], seq, seq * N * DT_NS,
                                             DT_NS, data, 0))
            live.handle(keys, stream, f"{keys.base}/{path}", payload, 0.0, source)


def test_seq_gap_calls_another_source_a_restart_whatever_the_numbers():
    a, b = new_source_id(), new_source_id()
    assert seq_gap(49, 600, a, a) == 550          # one publisher: batches lost
    assert seq_gap(49, 600, a, b) is None         # another publisher: started again
    assert seq_gap(49, 50, a, b) is None          # even at the very next number
    assert seq_gap(50, 49, a, a) == 0             # a late batch of the same publisher
    assert seq_gap(50, 49) is None                # without ids: a jump back is a restart


def test_a_restarted_publisher_seen_late_restarts_the_twin(live):
    """The emulator killed after 50 batches, its successor found 6 s later (at its batch
    600, sensor time 6 s): a restart, not 550 missing batches far ahead of the buffer."""
    feed(live, range(50), new_source_id())
    rt = live.cars["multi/rottweil/car1"]
    before = rt.outputs
    assert before > 0 and rt.restarts == 0
    feed(live, range(600, 650), new_source_id())
    drops = live.drops.as_dict()
    assert rt.restarts == 1, drops
    assert not any("gap" in d or "far ahead" in d for d in drops.values()), drops
    assert all(g.missing_batches == 0 for g in rt.guards.values())
    assert rt.outputs > before + 20, "the twin publishes on the new emulator's data"


def test_data_after_a_long_break_restart_the_twin(live):
    """One publisher, 550 batches (5.5 s, over the aligner's 4.1 s) lost on the way: the
    gap is counted and the twin starts again on the data that resume."""
    source = new_source_id()
    feed(live, range(50), source)
    rt = live.cars["multi/rottweil/car1"]
    before = rt.outputs
    feed(live, range(600, 650), source)
    assert rt.restarts == 1
    assert rt.guards[f"{rt.keys.base}/imu/cabin"].missing_batches == 550
    assert rt.outputs > before + 20, "the twin publishes on the data after the break"


# ---- real processes ------------------------------------------------------------------------

def _report(r: fb.CaseResult) -> None:
    print(f"\n{r.case}: {r.recovers}: recovery {r.recovery_s} s, lost {r.lost}, "
          f"kept {r.kept}; {r.details}")


@pytest.mark.integration
def test_kill_9_of_the_embedded_emulator_soon_after_its_start():
    r = fb.case_emulator(S)
    _report(r)
    assert r.recovery_s is not None, r.details
    assert r.recovery_s <= S["emulator_recovery_max_s"]
    # the restarted emulator was recognised: its first batch to arrive is counted as what
    # the twin never got, and no gap of the dead emulator's stream is
    assert r.lost["restarted_emulator_batches"] is not None, r.details
    assert r.lost["twin_missing_batches"] == 0
    assert r.kept, "nothing the server had buffered is lost"
    assert r.details["samples_after"] > r.details["samples_before_kill"]


@pytest.fixture(scope="module")
def cluster(tmp_path_factory):
    """A router, the emulator, a live worker and the bench as its clients: shared by the
    live, recorder and router cases (in this order)."""
    cl = fb.Cluster(tmp_path_factory.mktemp("faults"), S)
    yield cl
    cl.close()


@pytest.mark.integration
def test_kill_9_of_a_live_worker(cluster):
    r = fb.case_live(cluster)
    _report(r)
    assert r.recovery_s is not None and r.recovery_s <= S["live_recovery_max_s"]
    # the outputs missing between the two workers are counted, and match the outage
    assert r.lost["output_samples"] > 0
    assert r.lost["output_s"] <= r.recovery_s * S["emulator_speed"] + 1.0
    assert r.lost["output_batches_in_sequence"] == 0
    assert r.kept


@pytest.mark.integration
def test_kill_9_of_the_recorder(cluster):
    r = fb.case_record(cluster)
    _report(r)
    assert r.details["recovered"], "an unfinished file, read with recovery"
    assert r.details["messages"] > 0
    assert r.lost["holes"] == 0, "nothing recorded is missing from the file"
    # every batch older than the bound at the kill is in the file: the tail is bounded
    assert r.lost["older_than_bound"] == 0
    assert r.lost["tail_s"] <= S["record_tail_bound_s"]
    assert r.kept


@pytest.mark.integration
def test_a_router_restart_with_every_part_a_client(cluster):
    r = fb.case_router(cluster)
    _report(r)
    assert r.recovery_s is not None, r.details
    assert r.recovery_s <= S["router_recovery_max_s"]
    # the router was down for longer than the twin bridges: it started again
    assert r.details["kill_to_router_up_s"] >= S["router_down_s"]
    # batches published while no router was up are lost, and counted, at the bench and
    # in the recording alike; what was recorded before the fault is all there
    # (each client counts its own: they find the new router a few batches apart)
    assert r.lost["sensor_batches_recording"] > 0 and r.lost["sensor_batches_bench"] > 0
    # the outage is counted in sensor time too, and covers the time the router was down
    assert r.lost["sensor_s"] >= S["router_down_s"]
    assert r.kept
    assert r.details["recording_after_router_up_s"] is not None


@pytest.mark.integration
def test_kill_9_of_the_server_and_a_restart_on_its_data():
    r = fb.case_server(S)
    _report(r)
    assert r.recovery_s is not None and r.recovery_s <= S["server_recovery_max_s"]
    assert r.lost == {"params_version": 0, "gap_result": 0, "ident_runs": 0}, r.details
    assert r.kept and r.details["old_parts_gone"]
    assert r.details["kill_to_health_ok_s"] is not None
