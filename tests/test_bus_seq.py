"""Batch sequence numbers are 32 bits and wrap: a step across the wrap is no loss, and a
jump back is a publisher that started again (counted as ``restarted``), never billions of
missing batches (issue 14: "gap: 4294961327 batch(es) missing")."""

from __future__ import annotations

import logging

import numpy as np

from twin.bus import wire
from twin.bus.stream import SEQ_MODULUS, DropLog, StreamGuard, seq_gap

IMU = wire.KIND_BY_NAME["imu"]
KEY = "multi/t/c/imu/cabin"


def batch(seq: int, t0_ns: int) -> bytes:
    return wire.encode(wire.Batch(IMU, seq, t0_ns, 1_000_000, np.zeros((10, 6)), 0))


def test_seq_gap_counts_across_the_wrap_and_calls_a_jump_back_a_restart():
    assert seq_gap(5, 6) == 0 and seq_gap(5, 9) == 3
    assert seq_gap(SEQ_MODULUS - 1, 0) == 0       # the wrap itself
    assert seq_gap(SEQ_MODULUS - 2, 1) == 2       # two lost across the wrap
    assert seq_gap(6000, 31) is None              # the publisher started again
    assert seq_gap(1, 0) is None
    assert seq_gap(0, (1 << 31)) == (1 << 31) - 1  # the largest forward gap
    assert seq_gap(0, (1 << 31) + 1) is None


def test_a_restarted_publisher_is_counted_as_restarted_not_as_a_gap(caplog):
    drops = DropLog()
    guard = StreamGuard(KEY, drops, IMU)
    t = 0
    for seq in range(6000, 6010):
        t += 10_000_000
        assert guard.check(batch(seq, t)) is not None
    with caplog.at_level(logging.WARNING, logger="twin.bus"):
        for seq in range(0, 3):  # the same key, a new publisher, sensor time goes on
            t += 10_000_000
            assert guard.check(batch(seq, t)) is not None
    assert guard.restarts == 1 and guard.missing_batches == 0
    counts = drops.as_dict()[KEY]
    assert counts == {"restarted": 1}
    text = caplog.text
    assert "restarted" in text and "4294961" not in text
    # a real gap after the restart is still counted as one
    t += 30_000_000
    assert guard.check(batch(5, t)) is not None
    assert guard.missing_batches == 2 and drops.as_dict()[KEY]["gap"] == 2
