"""The aligner (twin.live.align) against the series it was fed: batches of random sizes
that wrap its ring many times, the streams interleaved at latencies of their own, come
out as the original rows, in order, with nothing bridged; a stream that stops is bridged by
holding its last value, counted."""

import numpy as np
import pytest

from twin.live.align import COLUMNS, STREAMS, WIDTHS, Aligner

DT_NS = 1_000_000


def series(rng, n):
    return {s: rng.normal(size=(n, WIDTHS[s])) for s in STREAMS}


def batches(rng, n):
    """(stream, first index, rows) of every stream, cut at random sizes 1..25."""
    out = []
    for s in STREAMS:
        k = 0
        while k < n:
            m = int(rng.integers(1, 26))
            out.append((s, k, min(m, n - k)))
            k += m
    return out


@pytest.mark.parametrize("seed", range(5))
def test_interleaved_batches_come_out_as_the_series_across_many_ring_wraps(seed):
    rng = np.random.default_rng(seed)
    n, cap = 3000, 128  # the ring wraps about 23 times
    data = series(rng, n)
    todo = batches(rng, n)
    # arrival: when the batch is complete, plus a latency of each stream's own; a
    # stream's batches stay in order (as on one publisher's key), the streams interleave
    latency = {s: rng.uniform(0, 30) for s in STREAMS}
    todo.sort(key=lambda b: b[1] + b[2] - 1 + latency[b[0]])
    al = Aligner(DT_NS, max_wait=60, capacity=cap)
    got = {s: [] for s in STREAMS}
    for s, k, m in todo:
        al.add(s, 10**9 + k * DT_NS, data[s][k:k + m])
        while (ready := al.release()) is not None:
            for name in STREAMS:
                got[name].append(ready[1][:, COLUMNS[name]])
    for s in STREAMS:
        out = np.vstack(got[s])
        assert len(out) == n
        np.testing.assert_array_equal(out, data[s])
    assert al.bridged == {s: 0 for s in STREAMS} and al.late == 0


def test_a_stopped_stream_is_bridged_by_its_last_value_and_counted():
    rng = np.random.default_rng(9)
    data = series(rng, 200)
    al = Aligner(DT_NS, max_wait=40, capacity=64)
    out = []
    for k in range(0, 200, 10):
        for s in STREAMS:
            if s == "travel" and k >= 100:
                continue  # travel stops at sample 100
            al.add(s, k * DT_NS, data[s][k:k + 10])
        while (ready := al.release()) is not None:
            out.append(ready[1][:, COLUMNS["travel"]])
    travel = np.vstack(out)
    assert len(travel) == 200 - 40  # released up to 40 samples behind the newest (199)
    np.testing.assert_array_equal(travel[:100], data["travel"][:100])
    assert (travel[100:] == data["travel"][99]).all()
    assert al.bridged["travel"] == len(travel) - 100
