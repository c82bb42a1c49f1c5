"""The gap diagnosis's blind benchmark (twin gap benchmark): the CI-size run on the MuJoCo
plant through the command line, the drawn plant parameter sets, the out-of-library
effects in the MuJoCo plant, the native plant's refusal of them, and --plant native."""

import copy
import json
import subprocess
import sys
import tomllib

import numpy as np
import pytest

from twin import params as params_mod
from twin.errors import InputError
from twin.gap.accuracy import parameter_change_error, place_check
from twin.gap.accuracy_cases import (
    draw_bearing_error,
    draw_inertial_error,
    load_benchmark_config,
    plant_params,
)
from twin.gap.effects import EFFECT_NAMES
from twin.params import config_dir
from twin.tower.scenario import load_scenario

MOUNT = {"mount_compliance": {"actuator": 1, "f_hz": 30.0, "zeta": 0.03},
         "joint_play": {"actuator": 2, "f_hz": 30.0, "zeta": 0.03, "gap_m": 4.0e-4,
                        "soft_ratio": 0.1}}


def twin_cli(*args, timeout=600):
    return subprocess.run([sys.executable, "-m", "twin.cli", *args], capture_output=True,
                          text=True, timeout=timeout, stdin=subprocess.DEVNULL)


@pytest.fixture(autouse=True)
def _quiet():
    yield


def mujoco_scenario(effects=None, drive="ideal"):
    sc = load_scenario("gap_bench")
    sc.values["plant"]["model"] = "mujoco"
    sc.values["plant"]["drive"] = drive
    return sc.with_effects(effects or {}, seed=3)


# ---- the CI-size run on the MuJoCo plant ---------------------------------------------
@pytest.fixture(scope="module")
def ci_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("gap_bench_ci")
    res = twin_cli("gap", "benchmark", "--size", "ci", "--jobs", "2", "--json",
                   "--out", str(out), timeout=3600)
    assert res.returncode == 0, res.stderr[-2000:]
    return out, json.loads(res.stdout), res.stderr


@pytest.mark.slow
@pytest.mark.integration
def test_ci_run_is_blind_and_complete(ci_run):
    out, s, log = ci_run
    assert s["plant"] == "mujoco"
    labels = json.loads((out / "labels" / "labels.json").read_text())
    assert {c["plant"] for c in labels.values()} == {"mujoco"}
    counts = {e: sum(e in c["label"] for c in labels.values()) for e in EFFECT_NAMES}
    assert min(counts.values()) >= 1, counts
    assert s["cases_by_kind"]["inertial"] >= 1 and s["cases_by_kind"]["out_of_library"] >= 1
    for p in (out / "diagnoses").glob("*.json"):  # written without the labels
        assert "label" not in json.loads(p.read_text())
    assert "recording 1/" in log and "diagnosis 1/" in log  # progress from the start
    ool = [c for c in labels.values() if "unexplained" in c["label"]]
    for c in ool:  # the place was computed from the plant at labelling time
        assert c["truth"]["unexplained"]["axis"] in ("ax", "ay", "az", "gx", "gy", "gz")
        assert c["truth"]["unexplained"]["f_hz"] > 0
        assert c["truth"]["unexplained"]["mode_f_hz"] > 0  # the mount's mode, linearized


@pytest.mark.slow
@pytest.mark.integration
def test_ci_top1(ci_run):
    s = ci_run[1]
    assert s["top1_accuracy"] >= 0.9, s["confusion"]


@pytest.mark.slow
@pytest.mark.integration
def test_ci_none_never_claimed_with_an_effect(ci_run):
    assert ci_run[1]["none_claimed_when_present"] == 0


@pytest.mark.slow
@pytest.mark.integration
def test_ci_parameters_within_10_percent(ci_run):
    s = ci_run[1]
    assert s["params_within_10pct"] >= 0.9, [r for r in s["rows"] if r["param_errors"]]


@pytest.mark.slow
@pytest.mark.integration
def test_ci_median_shrink(ci_run):
    assert ci_run[1]["median_shrink_present"] >= 0.7


# ---- drawn plant parameter sets ------------------------------------------------------
def _changed(base, plant):
    return {k for k in base.values if base.values[k] != plant.values[k]}


@pytest.mark.slow
def test_drawn_parameter_sets_change_exactly_the_drawn_parameter():
    from twin.tower.mujoco_plant import MujocoPlant
    cfg = load_benchmark_config()
    base = params_mod.load()
    rng = np.random.default_rng(7)
    seen = set()
    for _ in range(40):
        truth = draw_inertial_error(cfg["parameter_draws"], rng, base)
        seen.add(truth["key"])
        plant = plant_params(truth)  # admissible, or it raises
        want = {truth["key"]} | ({"geometry.P0_to_Cbc_m"}
                                 if truth["key"] == "geometry.Bs_to_Cbc_m" else set())
        assert _changed(base, plant) == want
        got = np.ravel(plant[truth["key"]]) - np.ravel(base[truth["key"]])
        k = 0 if truth["index"] is None else truth["index"]
        assert got[k] == pytest.approx(truth["change"], rel=1e-12)
        assert np.count_nonzero(got) == 1
        assert truth["plant"] - truth["twin"] == pytest.approx(truth["change"])
        allowed = cfg["parameter_draws"][truth["key"]].get("indices")
        assert allowed is None or truth["index"] in allowed  # B_e only across its line
        if truth["key"] == "geometry.Bs_to_Cbc_m":  # the CoG moved, the IMU point P0 not
            assert np.abs(plant.points["P0_O"] - base.points["P0_O"]).max() < 1e-15
            assert np.abs(plant.points["Cbc_O"] - base.points["Cbc_O"]).max() > 0.009
    assert seen == set(cfg["parameter_draws"])
    for key in cfg["parameter_draws"]:  # the extremes of each range build and settle
        for sign in (-1, 1):
            d = cfg["parameter_draws"][key]
            value = base[key] if np.ndim(base[key]) == 0 else base[key][0]
            change = sign * (d["rel"][1] * value if "rel" in d else d["abs_m"][1])
            index = None if np.ndim(base[key]) == 0 else 0
            truth = {"key": key, "index": index, "change": change,
                     "name": key if index is None else f"{key}[{index}]"}
            plant = MujocoPlant(mujoco_scenario(drive="pi"), plant_params(truth))
            assert plant.equilibrium_residual < 1e-6, (key, sign)


def test_bearing_draw_and_its_score():
    cfg = load_benchmark_config()
    base = params_mod.load()
    truth = draw_bearing_error(cfg["strength"]["parameter_error"], np.random.default_rng(1),
                               base)
    assert truth["key"] in ("bearing.c_Nm_per_rad", "bearing.d_Nms_per_rad")
    lo, hi = cfg["strength"]["parameter_error"]["rel_change"]
    assert lo <= abs(truth["change"] / truth["twin"]) <= hi
    rel = [0.0] * 3
    rel[truth["index"]] = 1.05 * truth["change"] / truth["twin"]
    fallback = {"c_rel_change": rel, "d_rel_change": rel}
    errs, note = parameter_change_error(truth, fallback)
    assert note is None and errs[truth["name"]] == pytest.approx(0.05)
    changes = {"changes": {truth["name"]: {"twin": truth["twin"], "change":
                                           0.9 * truth["change"], "identifiable": True}}}
    assert parameter_change_error(truth, changes)[0][truth["name"]] == pytest.approx(0.1)
    changes["changes"][truth["name"]]["identifiable"] = False
    assert parameter_change_error(truth, changes) == ({}, "not identifiable")
    mass = {"key": "bodies.frame_cabin.mass_kg", "index": None,
            "name": "bodies.frame_cabin.mass_kg", "twin": 345.0, "change": 10.0}
    assert parameter_change_error(mass, fallback) == ({}, "not re-fittable")
    assert parameter_change_error(mass, changes) == ({}, "not re-fittable")


def test_a_failed_diagnosis_is_a_wrong_row_not_the_end_of_the_run(tmp_path):
    from twin.gap.accuracy import _diagnose, score
    bad = tmp_path / "case_000.mcap"
    bad.write_bytes(b"not an mcap file")
    result = _diagnose(str(bad))
    assert result["verdict"] == "error" and "case_000.mcap" in result["error"]
    label = {"label": ["delay"], "truth": {"delay": {"stream": "cabin", "delay_s": 0.005}},
             "param_change": None, "effects": {"delay": {}}}
    s = score({"case_000": label}, {"case_000": result}, "native")
    assert s["diagnosis_errors"] == 1 and s["top1_accuracy"] == 0.0
    assert s["rows"][0]["verdict"] == "error" and s["none_claimed_when_present"] == 0


def test_place_check():
    truth = {"axis": "gz", "f_hz": 30.0, "mode_f_hz": 33.0, "params": {"actuator": 2}}
    where = [{"axis": "gz", "f_lo_hz": 20.0, "f_hi_hz": 25.0, "share": 0.5}]
    res = {"where": where, "missing": {"poles": [{"f_hz": 12.0}, {"f_hz": 32.0}],
                                       "input": "f2"}}
    p = place_check(truth, res)  # 30 Hz lies in the band widened by one band (31.25)
    assert p["ok"] and p["missing"]["pole_ok"] and p["missing"]["input_ok"]
    assert p["missing"]["pole_mode_ok"] and p["missing"]["nearest_pole_mode_hz"] == 32.0
    truth["f_hz"] = 33.0
    p = place_check(truth, res)
    assert not p["band_ok"] and not p["ok"] and p["missing"]["pole_ok"]
    truth["f_hz"] = 36.0
    assert not place_check(truth, res)["missing"]["pole_ok"]
    res["where"][0]["axis"] = "gy"
    assert not place_check(truth, res)["axis_ok"]


# ---- out-of-library physics in the MuJoCo plant --------------------------------------
def _cabin_amplitude(effects, f_hz, actuator, amplitude_N=200.0):
    from twin.tower.mujoco_plant import MujocoPlant
    plant = MujocoPlant(mujoco_scenario(effects))
    n = 2000
    t = np.arange(n) / plant.fs_hz
    f = np.zeros((n, 2))
    f[:, actuator - 1] = amplitude_N * np.sin(2 * np.pi * f_hz * t) * np.minimum(t / 0.2, 1)
    cabin = plant.advance(f).truth_cabin[n // 2:]
    phasor = np.exp(-2j * np.pi * f_hz * t[n // 2:])
    return np.abs(phasor @ (cabin - cabin.mean(axis=0))) * 2 / (n // 2)


@pytest.mark.slow
@pytest.mark.parametrize("name", list(MOUNT))
def test_out_of_library_effect_changes_the_cabin_at_its_frequency(name):
    eff = {name: MOUNT[name]}
    actuator, f_hz = MOUNT[name]["actuator"], MOUNT[name]["f_hz"]
    at_mode = _cabin_amplitude(eff, f_hz, actuator) / _cabin_amplitude({}, f_hz, actuator)
    low = (_cabin_amplitude(eff, f_hz / 10, actuator)
           / _cabin_amplitude({}, f_hz / 10, actuator))
    assert at_mode.min() > 3.0, at_mode  # the mount's mode, driven by its actuator
    from twin.gap.accuracy_cases import mount_mode_hz
    mode = mount_mode_hz(mujoco_scenario(eff), params_mod.load())
    assert abs(mode / f_hz - 1) < 0.05, mode  # near the drawn f_hz, shifted by the coupling
    assert np.abs(low - 1).max() < 0.05, low  # a tenth of it: quasi-static, as before


def test_native_plant_refuses_out_of_library_effects():
    sc = load_scenario("gap_bench")
    assert sc["plant"]["model"] == "native"
    for name, eff in MOUNT.items():
        with pytest.raises(InputError, match="needs plant.model = 'mujoco'"):
            sc.with_effects({name: eff})
    with pytest.raises(InputError, match="one only"):
        mujoco_scenario(MOUNT)
    bad = copy.deepcopy(MOUNT["mount_compliance"])
    bad["actuator"] = 3
    with pytest.raises(InputError, match="actuator"):
        mujoco_scenario({"mount_compliance": bad})


@pytest.mark.slow
@pytest.mark.integration
def test_native_plant_benchmark_through_the_cli(tmp_path):
    """--plant native on a small size of the default settings: no out-of-library case."""
    cfg = tomllib.loads((config_dir() / "gap_benchmark.toml").read_text())
    text = (config_dir() / "gap_benchmark.toml").read_text()
    assert "[sizes.ci]" in text
    tiny = text.replace("[sizes.ci]", "[sizes.tiny]\nper_effect = 0\nnone = 0\npairs = 0\n"
                        "inertial = 1\nout_of_library = 1\n\n[sizes.ci]")
    path = tmp_path / "bench.toml"
    path.write_text(tiny)
    assert tomllib.loads(tiny)["sizes"]["tiny"]["inertial"] == 1 and cfg["plant"] == "mujoco"
    res = twin_cli("gap", "benchmark", "--plant", "native", "--size", "tiny", "--config",
                   str(path), "--jobs", "1", "--json", "--out", str(tmp_path / "out"))
    assert res.returncode == 0, res.stderr[-2000:]
    s = json.loads(res.stdout)
    assert s["plant"] == "native" and s["cases"] == 1
    assert s["cases_by_kind"] == {"library": 0, "inertial": 1, "out_of_library": 0}
    labels = json.loads((tmp_path / "out" / "labels" / "labels.json").read_text())
    assert [c["plant"] for c in labels.values()] == ["native"]
    assert "on the native plant" in res.stderr
    # --reuse: the case is drawn as before, so its recording is diagnosed again, not made
    (tmp_path / "out" / "diagnoses" / "stale.json").write_text("{}")
    again = twin_cli("gap", "benchmark", "--plant", "native", "--size", "tiny", "--config",
                     str(path), "--jobs", "1", "--json", "--out", str(tmp_path / "out"),
                     "--reuse")
    assert again.returncode == 0, again.stderr[-2000:]
    assert "(1 reused)" in again.stderr and "written" not in again.stderr
    assert "recording 1/1 labelled" in again.stderr
    assert json.loads(again.stdout)["rows"][0]["verdict"] == s["rows"][0]["verdict"]
    assert not (tmp_path / "out" / "diagnoses" / "stale.json").exists()
    assert json.loads((tmp_path / "out" / "labels" / "labels.json").read_text()) == labels
