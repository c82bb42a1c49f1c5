"""CSV interchange <-> MCAP: import, export, round trip of values, bad input."""

import json
import subprocess
import sys
import time

import numpy as np
import pytest

from twin import interchange
from twin.bus import wire
from twin.bus.keys import CarKeys
from twin.errors import InputError
from twin.record import csv_io, mcap_io

CAR = CarKeys("rottweil", "car1")


def write_csv(path, n=95, t0=2.5, rate_hz=1000.0, seed=3):
    rng = np.random.default_rng(seed)
    cols = {"t": t0 + np.arange(n) / rate_hz}
    for name in ("s", "v", "f1", "f2", "i1"):
        cols[name] = rng.normal(size=n) * 100
    for b in ("cabin", "sledge"):
        for c in interchange.IMU_COLUMNS:
            cols[f"{b}_{c}"] = rng.normal(size=n)
    interchange.write_csv(path, cols, precision=17)
    return cols


def test_import_layout(tmp_path):
    cols = write_csv(tmp_path / "in.csv")
    s = csv_io.import_csv(tmp_path / "in.csv", tmp_path / "r.mcap", CAR)
    assert s.samples == 95 and s.rate_hz == pytest.approx(1000.0)
    assert s.messages == {k: 10 for k in (CAR.imu("cabin"), CAR.imu("sledge"),
                                          CAR.actuator_state(1), CAR.actuator_state(2),
                                          CAR.travel)}
    assert s.zero_filled[CAR.actuator_state(2)] == ["i_q", "i_d", "u_q", "u_d"]
    assert s.zero_filled[CAR.travel] == ["a"]
    rec = mcap_io.read_recording(tmp_path / "r.mcap")
    first = [m.batch for m in rec.messages if m.key == CAR.actuator_state(1)]
    assert [b.n for b in first] == [10] * 9 + [5]
    assert first[0].t0_ns == 2_500_000_000 and first[0].dt_ns == 1_000_000
    # Unix times: the file's first sample at the import, its batch published at its last
    m0 = rec.messages[0]
    assert abs(m0.log_time_ns - time.time_ns()) < 60e9
    assert m0.publish_time_ns - m0.log_time_ns == 9_000_000
    np.testing.assert_array_equal(first[0].data[:, 0], cols["f1"][:10])
    np.testing.assert_array_equal(first[0].data[:, 1], cols["i1"][:10])
    assert rec.channel(CAR.travel).message_encoding == "protobuf"
    assert rec.chunks == 1  # chunks by size, not one per batch
    offsets = {c.metadata["sensor_to_unix_offset_ns"] for c in rec.channels.values()}
    assert len(offsets) == 1  # every stream on the same offset


@pytest.mark.integration
def test_csv_round_trip_values(tmp_path):
    cols = write_csv(tmp_path / "in.csv")
    csv_io.import_csv(tmp_path / "in.csv", tmp_path / "r.mcap", CAR)
    r = subprocess.run([sys.executable, "-m", "twin.cli", "recording", "export",
                        str(tmp_path / "r.mcap"), str(tmp_path / "out.csv"), "--json"],
                       capture_output=True, text=True, timeout=30)
    assert r.returncode == 0, r.stderr
    assert json.loads(r.stdout)["rows"] == 95
    back = interchange.read_csv(tmp_path / "out.csv")
    np.testing.assert_allclose(back["t"], cols["t"], rtol=0, atol=1e-9)
    for name, values in cols.items():
        if name != "t":
            np.testing.assert_array_equal(back[name], values, err_msg=name)
    # Columns the CSV lacked come back as the zeros the import filled in.
    np.testing.assert_array_equal(back["i2"], 0.0)
    np.testing.assert_array_equal(back["a"], 0.0)


def test_export_aligns_offset_clocks(tmp_path):
    """A stream whose clock is 0.3 ms off is matched to the nearest sample."""
    w = mcap_io.RecordingWriter(tmp_path / "r.mcap")
    imu, trav = wire.KIND_BY_NAME["imu"], wire.KIND_BY_NAME["travel"]
    for seq in range(5):
        b = wire.Batch(imu, seq, seq * 10_000_000, 1_000_000, np.full((10, 6), seq), 1)
        w.add(CAR.imu("cabin"), b)
        if seq:  # the travel stream starts one batch late
            b = wire.Batch(trav, seq, seq * 10_000_000 + 300_000, 1_000_000,
                           np.full((10, 3), -seq), 1)
            w.add(CAR.travel, b)
    w.close()
    s = csv_io.export_csv(tmp_path / "r.mcap", tmp_path / "o.csv")
    back = interchange.read_csv(tmp_path / "o.csv")
    assert s.rows == 40 and back["t"][0] == pytest.approx(0.010)
    np.testing.assert_array_equal(back["s"], -np.repeat(np.arange(1, 5), 10))
    np.testing.assert_array_equal(back["cabin_ax"], np.repeat(np.arange(1, 5), 10))


@pytest.mark.integration
@pytest.mark.parametrize("content, match", [
    ("x,cabin_ax\n0,1\n1,2\n", "no time column"),
    ("t,cabin_ax\n0,1\n0.001,abc\n", "not a number"),
    ("t,foo\n0,1\n0.001,2\n", "no stream columns"),
    ("t,f1\n0,1\n0.001,2\n0.0035,3\n", "irregular"),
])
def test_bad_csv_exit_2_one_line(tmp_path, content, match):
    bad = tmp_path / "bad.csv"
    bad.write_text(content)
    with pytest.raises(InputError, match=match):
        csv_io.import_csv(bad, tmp_path / "r.mcap", CAR)
    r = subprocess.run([sys.executable, "-m", "twin.cli", "recording", "import", str(bad),
                        str(tmp_path / "r.mcap")], capture_output=True, text=True, timeout=30)
    assert r.returncode == 2 and r.stdout == ""
    assert len(r.stderr.strip().splitlines()) == 1 and match in r.stderr, r.stderr


def test_long_recordings_keep_a_regular_time(tmp_path):
    """Past 1000 s ten digits leave 1 us of a 1 ms step: the writer keeps every digit of
    t, and a file made elsewhere with time printed to 1 us (steps of 1.000 and 1.001 ms
    on one regular grid) still reads as regular; a real gap does not."""
    from twin.errors import InputError
    from twin.interchange import read_csv, sampling_rate, write_csv

    t = 1000.0 + np.arange(3000) * 0.00100002          # a sensor clock 20 ppm fast
    path = write_csv(tmp_path / "long.csv", {"t": t, "f1": np.zeros(3000)})
    back = read_csv(path).columns["t"]
    assert np.array_equal(back, t)
    assert sampling_rate(back, "long") == pytest.approx(1 / 0.00100002, rel=1e-9)
    printed = np.round(t, 6)
    assert np.ptp(np.diff(printed)) > 0.9e-6            # uneven steps, as printed
    assert sampling_rate(printed, "printed") == pytest.approx(1 / 0.00100002, rel=1e-6)
    gap = printed.copy()
    gap[1500:] += 0.0005
    with pytest.raises(InputError, match="irregular time"):
        sampling_rate(gap, "gap")


def test_short_gaps_filled_and_marked_longer_ones_refused():
    """Dropped batches leave whole multiples of the step: put back by interpolation
    and marked; a gap past the limit, or a step that is no whole multiple, is not."""
    from twin.errors import InputError
    from twin.interchange import fill_short_gaps, sampling_rate

    t = 5.0 + np.arange(2000) * 0.001
    ramp = 3.0 * t - 1.0
    keep = np.ones(2000, dtype=bool)
    keep[300:310] = keep[1200:1250] = False                  # one batch, then five
    cols = {"t": t[keep], "f1": ramp[keep]}
    out = fill_short_gaps(cols, "rec", max_gap_s=0.05)
    assert out.count == 2 and out.filled.sum() == 60
    assert np.array_equal(out.filled, ~keep)
    assert np.allclose(out.columns["t"], t, atol=1e-12)
    assert np.allclose(out.columns["f1"], ramp, atol=1e-9)
    assert sampling_rate(out.columns["t"], "rec") == pytest.approx(1000.0, rel=1e-9)
    short = fill_short_gaps(cols, "rec", max_gap_s=0.02)     # the 50-sample gap stays
    assert short.count == 1
    with pytest.raises(InputError, match="irregular time"):
        sampling_rate(short.columns["t"], "rec")
    odd = {"t": np.concatenate([t[:500], t[500:] + 0.0005]), "f1": ramp}
    assert fill_short_gaps(odd, "odd", max_gap_s=0.05).count == 0


def twin_recording(path, batches=6, legacy=False):
    """A car's cabin IMU, and the twin's outputs from the second batch on, and health.
    ``legacy``: the outputs as recordings before the one output batch a block hold them,
    the prediction and the residual on keys of their own."""
    w = mcap_io.RecordingWriter(path)
    imu, resid = wire.KIND_BY_NAME["imu"], wire.KIND_BY_NAME["residual"]
    for seq in range(batches):
        t0 = 5_000_000_000 + seq * 10_000_000
        b = wire.Batch(imu, seq, t0, 1_000_000, np.full((10, 6), float(seq)), 0)
        w.add(CAR.imu("cabin"), b)
        predicted, residual = np.full((10, 6), seq + 0.5), np.full((10, 6), -0.5)
        if seq and legacy:
            w.add(f"{CAR.twin_base}/predicted/imu/cabin",
                  wire.Batch(imu, seq, t0, 1_000_000, predicted, 0))
            w.add(f"{CAR.twin_base}/residual/imu/cabin",
                  wire.Batch(resid, seq, t0, 1_000_000, residual, 0))
        elif seq:
            w.add(CAR.output, wire.Batch(wire.TWIN_OUTPUT, seq, t0, 1_000_000,
                                         np.hstack([predicted, residual]), 0))
        w.add_json(CAR.health, {"car": CAR.base, "status": "running", "lag_s": seq * 0.01,
                                "outputs": seq, "reason": None})
    w.close()


@pytest.mark.parametrize("legacy", [False, True])
def test_export_twin_outputs_and_health(tmp_path, legacy):
    twin_recording(tmp_path / "r.mcap", legacy=legacy)
    s = csv_io.export_csv(tmp_path / "r.mcap", tmp_path / "o.csv", twin=True)
    back = interchange.read_csv(tmp_path / "o.csv")
    assert s.rows == 50 and back["t"][0] == pytest.approx(5.010)  # where the twin has rows
    np.testing.assert_array_equal(back["predicted_ax"], back["cabin_ax"] + 0.5)
    np.testing.assert_array_equal(back["residual_gz"], -0.5)
    h = csv_io.export_health(tmp_path / "r.mcap", tmp_path / "h.csv")
    rows = interchange.read_csv(tmp_path / "h.csv")
    assert h.rows == 6 and h.car == "rottweil/car1"
    np.testing.assert_allclose(rows["lag_s"], np.arange(6) * 0.01)
    np.testing.assert_array_equal(rows["running"], 1.0)
    assert abs(rows["t"][0] - time.time()) < 60


@pytest.mark.integration
@pytest.mark.parametrize("opts", [[], ["--twin"], ["--health"]])
def test_export_refuses_a_missing_folder_exit_2(tmp_path, opts):
    twin_recording(tmp_path / "r.mcap")
    out = tmp_path / "no" / "such" / "o.csv"
    r = subprocess.run([sys.executable, "-m", "twin.cli", "recording", "export",
                        str(tmp_path / "r.mcap"), str(out), *opts], capture_output=True,
                       text=True, timeout=30)
    assert r.returncode == 2 and r.stdout == "", r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "does not exist" in r.stderr, r.stderr
    assert not out.parent.exists()


def test_export_twin_needs_twin_outputs(tmp_path):
    write_csv(tmp_path / "in.csv")
    csv_io.import_csv(tmp_path / "in.csv", tmp_path / "r.mcap", CAR)
    with pytest.raises(InputError, match="no twin output"):
        csv_io.export_csv(tmp_path / "r.mcap", tmp_path / "o.csv", twin=True)
    with pytest.raises(InputError, match="0 health channels"):
        csv_io.export_health(tmp_path / "r.mcap", tmp_path / "h.csv")
