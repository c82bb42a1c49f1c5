"""The sim-to-real gap diagnosis (twin.gap) on real emulator recordings written to disk:
the paper's case, the command line and its errors, the linear twin it rests on, the
experiments it finds, and the blind benchmark at its CI size."""

import json
import subprocess
import sys

import numpy as np
import pytest

from twin.gap import diagnose, read_gap_data
from twin.gap.data import from_columns
from twin.gap.linear_twin import LinearTwin
from twin.gap.problem import CABIN, LINEAR_OUTPUTS
from twin.gap.replay import replay
from twin.gap.segments import find_segments
from twin.gap.settings import load_settings
from twin.gap.spectra import BandPass
from twin.model import layout as L
from twin.model.car import CarModel
from twin.tower.offline import scenario_columns, write_scenario_mcap
from twin.tower.scenario import load_scenario

DURATION_S = 92.0  # the gap benchmark's recording: three experiments and two rides


def twin_cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "twin.cli", *args], capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL)


@pytest.fixture(scope="module")
def paper_case(tmp_path_factory):
    """The paper's case (a cabin mode at 23 Hz along y) as the recorder writes it."""
    path = tmp_path_factory.mktemp("gap") / "fig6_cabin_mode.mcap"
    write_scenario_mcap(load_scenario("fig6_cabin_mode"), DURATION_S, path)
    return path


@pytest.fixture(scope="module")
def paper_result(paper_case, params):
    return diagnose(read_gap_data(paper_case), params).to_dict()


@pytest.mark.slow
def test_paper_case_names_the_cabin_mode_and_fixes_a95(paper_result):
    r = paper_result
    assert r["verdict"] == "structural_mode", r["description"]
    p = r["found_params"]["structural_mode"]
    assert abs(p["f_hz"] - 23.0) / 23.0 < 0.02
    assert abs(p["direction"][1]) > 0.99
    gap = r["gap"]
    err_before, err_after = gap["a95_error_before"], gap["a95_error_after"]
    assert max(err_after.values()) < 0.10, err_after
    assert err_after["y"] < err_before["y"]  # the mode is what made y's A95 wrong
    # where: the largest cells are on y around the mode
    top = r["where"][0]
    assert top["axis"] == "ay" and top["f_lo_hz"] < 30.0 and top["f_hi_hz"] > 15.0
    assert r["ranking"][0]["effect"] == "structural_mode"
    assert r["ranking"][0]["shrink"] > 0.9
    assert gap["after"] < 0.2 * gap["before"]
    shares = np.array(r["map"]["share"])
    assert abs(shares.sum() - 1.0) < 1e-9 and shares.shape == (6, len(r["map"]["bands_hz"]))


@pytest.mark.slow
def test_paper_case_locates_by_experiment_step_and_condition(paper_result):
    r = paper_result
    kinds = {s["kind"] for s in r["segments"]}
    assert {"excitation", "ride"} <= kinds
    assert abs(sum(s["share"] for s in r["segments"]) - 1.0) < 1e-9
    # the stepped-sine steps near the mode carry the mismatch, significantly
    near = [s for s in r["steps"] if 15.0 < s["f_hz"] < 30.0]
    far = [s for s in r["steps"] if s["f_hz"] < 13.0]
    assert near and far
    assert max(s["mismatch"] for s in near) > 5 * max(s["mismatch"] for s in far)
    assert max(s["z"] for s in near) > 10
    assert {"actuator", "amplitude", "speed"} <= set(r["conditions"])
    sig = r["signals"]
    assert len(sig["t_s"]) == len(sig["measured"]) == len(sig["twin_plus_effect"]) > 100
    m, t, f = (np.array(sig[k]) for k in ("measured", "twin", "twin_plus_effect"))
    assert np.std(m - f) < 0.5 * np.std(m - t)


@pytest.mark.slow
def test_dropped_batches_are_filled_and_the_verdict_holds(paper_case, paper_result, params):
    """Batches lost on the bus (10 ms each, at random places) are put back and the
    settling after each is left out of the score: the paper's verdict stands."""
    from twin.record.csv_io import aligned_columns

    cols = aligned_columns(paper_case).columns
    n = len(cols["t"])
    rng = np.random.default_rng(12)
    keep = np.ones(n, dtype=bool)
    for k in rng.choice(np.arange(10, n // 10 - 1), size=3, replace=False):
        keep[10 * k:10 * k + 10] = False
    r = diagnose(from_columns({c: v[keep] for c, v in cols.items()}, "dropped"),
                 params).to_dict()
    assert r["filled"]["gaps"] == 3 and r["filled"]["samples"] == 30, r["filled"]
    assert 0 < r["filled"]["left_out_s"] <= 3 * (load_settings()["analysis"]["settle_s"] + 0.01)
    assert r["verdict"] == paper_result["verdict"], r["description"]
    f, f0 = (x["found_params"]["structural_mode"]["f_hz"] for x in (r, paper_result))
    assert abs(f - f0) / f0 < 0.005
    assert paper_result["filled"] == {"gaps": 0, "samples": 0, "left_out_s": 0.0}


@pytest.mark.integration
def test_cli_json_on_csv_and_mcap_agree(paper_case, tmp_path):
    csv = tmp_path / "fig6.csv"
    export = twin_cli("recording", "export", str(paper_case), str(csv))
    assert export.returncode == 0, export.stderr
    out = {}
    for path in (paper_case, csv):
        res = twin_cli("gap", str(path), "--json")
        assert res.returncode == 0, res.stderr
        out[path.suffix] = json.loads(res.stdout)  # one JSON object, nothing else
    for r in out.values():
        assert r["verdict"] == "structural_mode"
        assert set(r["where"][0]) == {"axis", "f_lo_hz", "f_hi_hz", "share"}
        assert {"effect", "params", "gap_before", "gap_after", "shrink", "evidence"} \
            <= set(r["ranking"][0])
        assert r["noise_floor"] > 0
    f_mcap = out[".mcap"]["found_params"]["structural_mode"]["f_hz"]
    f_csv = out[".csv"]["found_params"]["structural_mode"]["f_hz"]
    assert abs(f_mcap - f_csv) < 1e-3 * f_mcap


@pytest.mark.integration
def test_cli_bad_input_exits_2_naming_the_file(tmp_path):
    res = twin_cli("gap", str(tmp_path / "missing.mcap"))
    assert res.returncode == 2 and "missing.mcap" in res.stderr
    partial = tmp_path / "partial.csv"
    partial.write_text("t,cabin_ax\n0,0\n0.001,0\n0.002,0\n")
    res = twin_cli("gap", str(partial), "--json")
    assert res.returncode == 2 and "partial.csv" in res.stderr and "f1" in res.stderr
    assert res.stdout == ""
    cols = {c: np.zeros(3000) for c in ("f1", "f2", *(f"{b}_{a}" for b in ("cabin", "sledge")
                                                        for a in ("ax", "ay", "az", "gx",
                                                                  "gy", "gz")))}
    cols["t"] = np.arange(3000) / 1000.0
    short = tmp_path / "short.csv"
    short.write_text(",".join(cols) + "\n" + "\n".join(
        ",".join(f"{cols[c][k]:.6g}" for c in cols) for k in range(3000)) + "\n")
    res = twin_cli("gap", str(short))
    assert res.returncode == 2 and "short.csv" in res.stderr and "needs" in res.stderr


@pytest.mark.slow
def test_effect_free_standstill_is_none(params):
    cols = scenario_columns(load_scenario("standstill"), 30.0)
    r = diagnose(from_columns(cols, "standstill"), params).to_dict()
    assert r["verdict"] == "none", r["description"]
    assert abs(r["gap"]["excess_before"]) < 0.5
    assert r["gap"]["before"] < 2 * r["noise_floor"]


@pytest.fixture(scope="module")
def bench_run(params):
    """The twin over 20 s of the benchmark scenario, and its linearization."""
    cols = scenario_columns(load_scenario("gap_bench"), 20.0)
    data = from_columns(cols, "gap_bench")
    model = CarModel(params, "twin")
    lin = LinearTwin(model, 1.0 / data.fs_hz, LINEAR_OUTPUTS)
    run = replay(data, params)
    return data, run, lin, lin.run(lin.input_deviation(run.U))


def _nonlinear_change(data, params, set_p):
    """The nonlinear twin's cabin-IMU change when ``set_p(P)`` edits its parameters."""
    import twin.gap.replay as rp
    original = rp.CarModel

    class Edited(CarModel):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            set_p(self.P)
    rp.CarModel = Edited
    try:
        return replay(data, params).predicted
    finally:
        rp.CarModel = original


@pytest.mark.slow
@pytest.mark.parametrize("effect", ["stiffness", "cubic", "friction"])
def test_linear_twin_changes_match_the_nonlinear_twin(bench_run, params, effect):
    """The diagnosis tries effects as changes of the linearized twin; they must be the
    nonlinear twin's changes (eq. 3 with the bearing torque edited) to a few per cent."""
    data, run, lin, base = bench_run
    c = np.asarray(params["bearing.c_Nm_per_rad"])
    if effect == "stiffness":
        K = np.hstack([np.diag(0.08 * c), np.zeros((3, 3))])
        dy = lin.feedback_change(base.X, K)[:, CABIN]

        def edit(P):
            P[L.P_C:L.P_C + 3] *= 1.08
    elif effect == "cubic":
        kappa = 5e4
        dy = lin.bearing_change(base.X, c * kappa, np.zeros(3), np.ones(3))[:, CABIN]

        def edit(P):
            P[L.P_C3:L.P_C3 + 3] = kappa
    else:
        # smoothed over 5 mrad/s: sharper friction is the emulator's to test (the
        # benchmark), the nonlinear twin's one-evaluation step is no reference there
        dy = lin.bearing_change(base.X, np.zeros(3), np.full(3, 4.0),
                                np.full(3, 5e-3))[:, CABIN]

        def edit(P):
            P[L.P_FRICTION_T:L.P_FRICTION_T + 3] = 4.0
            P[L.P_FRICTION_W:L.P_FRICTION_W + 3] = 5e-3
    truth = _nonlinear_change(data, params, edit) - run.predicted
    an = load_settings()["analysis"]
    bp = BandPass(an["f_lo_hz"], an["f_hi_hz"], data.fs_hz, an["filter_order"])
    skip = 5000  # the start: the twin starts at the equilibrium without inputs
    t, d = bp(truth)[skip:, :3], bp(dy)[skip:, :3]  # in the band the diagnosis looks at
    assert np.linalg.norm(t) > 0
    err = np.linalg.norm(d - t) / np.linalg.norm(t)
    print(f"{effect}: linear change off the nonlinear one by {100 * err:.2f} %")
    assert err < 0.05


def test_experiments_found_from_the_inputs(bench_run):
    data = bench_run[0]
    segs = find_segments(data, load_settings()["segments"])
    exc = [s for s in segs if s.kind == "excitation"]
    assert {s.actuator for s in exc} == {1, 2}
    groups = {s.group for s in exc}
    assert len(groups) == 2  # 20 s: actuator 1 at 120 N, then actuator 2 at 200 N
    a2 = [s for s in exc if s.actuator == 2]
    assert all(180 < s.amplitude_N < 260 for s in a2)


def test_excitation_program_plays_its_blocks():
    from twin.tower.excitation import ScenarioExcitation
    exc = dict(load_scenario("gap_bench")["excitation"])
    ex = ScenarioExcitation(exc, 0.01)
    fs = 1000.0
    t = np.arange(0, 60, 1 / fs)
    f = ex.forces(t, np.zeros_like(t), 1 / fs)
    block = exc["step_s"] * len(exc["frequencies_hz"])
    for k, (actuator, amplitude) in enumerate(exc["program"]):
        sl = slice(int((exc["start_s"] + k * block + 1) * fs),
                   int((exc["start_s"] + (k + 1) * block - 1) * fs))
        assert abs(np.abs(f[sl, actuator - 1]).max() - amplitude) < 0.01 * amplitude
        assert np.abs(f[sl, 2 - actuator]).max() == 0.0
    assert not f[t >= exc["stop_s"]].any()


@pytest.mark.slow
def test_long_recording_is_fitted_on_a_span_and_holds_on_the_rest(tmp_path, params):
    """A 200 s recording (the experiments twice) is fitted on the 120 s holding the most
    experiments; the mode found there closes the gap on the whole, most of which the
    fit never saw."""
    sc = load_scenario("gap_long")
    path = write_scenario_mcap(sc, 200.0, tmp_path / "long.mcap")
    res = diagnose(read_gap_data(path), params).to_dict()
    a, b = res["fit_span_s"]
    assert b - a == pytest.approx(load_settings()["analysis"]["fit_span_s"], abs=0.01)
    assert res["verdict"] == "structural_mode", res["description"]
    mode = res["found_params"]["structural_mode"]
    truth = sc.effects["structural_mode"]
    assert mode["f_hz"] == pytest.approx(truth["f_hz"], rel=0.01)
    assert abs(mode["gain"]) == pytest.approx(truth["gain"], rel=0.05)
    gap = res["gap"]
    assert gap["excess_after"] < 0.05 * gap["excess_before"]
