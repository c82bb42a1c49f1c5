"""Recovery of the bearing parameters from stepped-sine data made by the model itself.

One noise-free simulation of the full plan (59 steps, both actuators, 1 kHz) serves all
tests; the noisy runs add independent noise realisations to it, which is legitimate
because the IMU and force noise are additive and independent of the motion. The record
must be free of systematic errors well below the noise's standard errors (down to 1e-5
of |G| near the modes): settled for 12 time constants of the slowest mode, with the
stepper's input hold corrected (:func:`twin.ident.synth.simulate`), and fitted with the
linearization at the fitted c (:func:`twin.ident.fit.fit`).
"""

import subprocess
import sys

import numpy as np
import pytest

from twin.ident import synth
from twin.ident.config import load_config
from twin.ident.correlation import estimate
from twin.ident.fit import PARAM_NAMES, ResponseModel, fit
from twin.ident.plan import plan_for_model
from twin.ident.records import from_columns
from twin.model.car import CarModel
from twin.model.linear import linearize

C_FACTORS = [1.2, 0.75, 1.15]    # truth relative to Table 1: each off by 10 to 30 %
D_FACTORS = [0.8, 1.3, 1.1]
N_SEEDS = 40                     # 240 interval checks: a 90 % rate is resolved to ~2 %


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def truth(params):
    c = (np.array(params["bearing.c_Nm_per_rad"]) * C_FACTORS).tolist()
    d = (np.array(params["bearing.d_Nms_per_rad"]) * D_FACTORS).tolist()
    return params.replace(**{"bearing.c_Nm_per_rad": c, "bearing.d_Nms_per_rad": d})


@pytest.fixture(scope="module")
def record(truth, cfg):
    plan = plan_for_model(cfg["plan"], linearize(CarModel(truth)), cfg["detect"]["settle_s"])
    return synth.simulate(plan, truth, (1, 2), cfg["plan"]["fs_hz"],
                          cfg["synth"]["oversample"])


@pytest.fixture(scope="module")
def start_model(params):
    return ResponseModel(params)


def _true_vector(truth):
    return np.array(list(truth["bearing.c_Nm_per_rad"]) + list(truth["bearing.d_Nms_per_rad"]))


def _fit(cols, params, cfg, model, tied=None):
    d = from_columns(cols)
    resp = estimate(d.f1, d.f2, d.Y, d.fs_hz, cfg["detect"])
    return fit(resp, params, cfg["fit"], tied=tied, model=model, verify=False)


@pytest.mark.slow
def test_noise_free_recovery(record, truth, params, cfg, start_model):
    res = _fit(record, params, cfg, start_model)
    got = np.array([res.params[k] for k in PARAM_NAMES])
    err = np.abs(got / _true_vector(truth) - 1)
    assert err.max() < 0.005, dict(zip(PARAM_NAMES, err, strict=True))
    modes = linearize(CarModel(truth)).modes()
    assert [m.f_hz for m in res.modes] == pytest.approx(sorted(m.f_hz for m in modes), rel=1e-3)


@pytest.mark.slow
def test_confidence_intervals_cover_the_truth(record, truth, params, cfg, start_model):
    true = _true_vector(truth)
    covered = []
    for seed in range(N_SEEDS):
        noisy = synth.add_noise(record, cfg["noise"]["imu_rms_mps2"],
                                cfg["noise"]["force_rms_N"], seed=1000 + seed)
        res = _fit(noisy, params, cfg, start_model)
        lo = np.array([res.ci95[k][0] for k in PARAM_NAMES])
        hi = np.array([res.ci95[k][1] for k in PARAM_NAMES])
        covered.append((lo <= true) & (true <= hi))
    rate = np.mean(covered)
    print(f"\ncoverage {rate:.3f}")
    assert rate >= 0.9, f"coverage {rate:.2f}, per parameter {np.mean(covered, axis=0)}"


@pytest.mark.slow
def test_tied_fit_keeps_one_law(record, params, cfg, start_model):
    res = _fit(record, params, cfg, start_model, tied="sqrt")
    ratio = [res.params[f"d_{a}"] / np.sqrt(res.params[f"c_{a}"])
             for a in ("alpha", "beta", "gamma")]
    assert np.ptp(ratio) < 1e-9 * ratio[0]
    assert res.extra["kappa"] == pytest.approx(ratio[0])
    lo, hi = res.to_dict()["extra_ci95"]["kappa"]  # the tied law's interval is reported
    assert 0 < lo < res.extra["kappa"] < hi


@pytest.mark.integration
def test_cli_fit_json_and_bad_file(tmp_path, record, truth):
    import json

    from twin.cli import main
    from twin.interchange import write_csv

    # a short part of the record (first steps of actuator 2 are enough for the shape)
    n = len(record["t"])
    cols = {k: v[n // 2: n // 2 + 60000] for k, v in record.items()}
    cols["t"] = cols["t"] - cols["t"][0]
    path = write_csv(tmp_path / "rec.csv", cols)
    proc = subprocess.run([sys.executable, "-m", "twin.cli", "ident", "frf", str(path),
                           "--json"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert {"responses", "linearity", "warnings"} <= set(out)
    out = out["responses"][0]
    assert out["actuator"] == 2 and {"f_hz", "ax", "ay", "az", "stderr", "thd"} <= set(out)
    bad = tmp_path / "bad.csv"
    text = path.read_text().splitlines()
    text[5] = text[5].replace(text[5].split(",")[3], "nan", 1)
    bad.write_text("\n".join(text))
    assert main(["ident", "frf", str(bad)]) == 2
    flat = tmp_path / "flat.csv"
    write_csv(flat, {**cols, "f1": 0 * cols["f1"], "f2": 0 * cols["f2"]})
    assert main(["ident", "fit", str(flat), "--json"]) == 2


@pytest.mark.parametrize("f_hz", [(4.5, 4.7, 4.9), (5.0, 5.5, 6.0), (5.0, 5.5), (5.5,), (5.5, 9.5)])
def test_short_plans_fit_or_warn_but_never_crash(params, cfg, start_model, f_hz):
    """Few steps near one mode (an identification run from the dashboard): the fit may be
    poor, and says so, but it returns (found by the live runs: overdamped trial modes,
    no degrees of freedom)."""
    from twin.ident.correlation import Response
    c = np.array(params["bearing.c_Nm_per_rad"]) * 0.75
    d = np.array(params["bearing.d_Nms_per_rad"]) * 3.0
    f = np.array(f_hz)
    H = start_model.frf(c, d, f)[:, :, 0]  # actuator 1 -> cabin ax, ay, az
    n = len(f)
    resp = Response(1, f, H, np.abs(H) * 1e-3 + 1e-9, np.full((n, 3), 60.0),
                    np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n), np.full(n, 8))
    res = fit([resp], params, cfg["fit"])
    out = res.to_dict()
    assert set(out["params"]) == set(PARAM_NAMES)
    assert all(np.isfinite(v) and v > 0 for v in out["params"].values())
