"""Adopting an identification run's fit against a real ``twin serve --scenario standstill``
(uvicorn, the embedded emulator over zenoh on loopback): an unusable fit is refused with
its reasons (409) and adopted only when forced, which the version and the run record; a
usable one is adopted as it is. The verdict itself (twin.ident.usability) on fit objects,
and ``twin ident fit --json``'s ``usable``. Figures print with ``pytest -s``.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys

import numpy as np
import pytest
from path_helpers import ENV, ROOT
from server_helpers import ServedTwin, live_run_server_config, wait_run

from twin.ident.config import load_config
from twin.ident.usability import judge

CAR = "rottweil/car1"
C_KEY = "bearing.c_Nm_per_rad"




@pytest.fixture(scope="module")
def served(tmp_path_factory):
    data = tmp_path_factory.mktemp("adopt")
    with ServedTwin(data, scenario="standstill", speed=5.0, viser=False,
                    extra=("--config", live_run_server_config(data))) as s:
        s.wait_for_car(CAR, samples=2000)
        yield s


def version_in_force(served) -> int:
    return served.anonymous.get("/api/params").json()["version"]


# ---- the verdict on fit objects -----------------------------------------------------------
GOOD = {"chi2_per_dof": 1.3,
        "params": {"c_alpha": 8e5, "c_beta": 2.4e6, "c_gamma": 6e5,
                   "d_alpha": 2100.0, "d_beta": 3700.0, "d_gamma": 1800.0},
        "ci95": {"c_alpha": [7.9e5, 8.1e5], "c_beta": [2.3e6, 2.5e6],
                 "c_gamma": [5.9e5, 6.1e5], "d_alpha": [2000.0, 2200.0],
                 "d_beta": [3500.0, 3900.0], "d_gamma": [1700.0, 1900.0]},
        "modes": [{"f_hz": 5.5, "zeta": 0.02}, {"f_hz": 11.3, "zeta": 0.03},
                  {"f_hz": 11.7, "zeta": 0.03}]}
START_HZ = [5.50, 11.33, 11.65]


def test_the_verdict_names_every_reason():
    cfg = load_config()
    band = cfg["fit"]["peak_search_rel"]
    assert judge(GOOD, START_HZ, cfg["adopt"], band) == {"usable": True, "reasons": []}
    bad = json.loads(json.dumps(GOOD))
    bad["chi2_per_dof"] = 9e4
    bad["ci95"]["d_beta"] = [10.0, 9e4]              # half-width 45 000 > 3700
    bad["ci95"]["c_gamma"] = [None, 7e5]             # strict JSON of an infinite bound
    bad["modes"][1]["f_hz"] = 11.33 * (1 - band) - 0.01
    v = judge(bad, START_HZ, cfg["adopt"], band)
    print("\n" + "\n".join(v["reasons"]))
    assert v["usable"] is False and len(v["reasons"]) == 4
    assert v["reasons"][0].startswith("chi2/dof 9e+04 is above")
    assert any(r.startswith("d_beta: 95 % interval") for r in v["reasons"])
    assert any(r.startswith("c_gamma: no finite") for r in v["reasons"])
    assert any(r.startswith("mode 2 moved from 11.33 Hz") for r in v["reasons"])
    gone = {**GOOD, "modes": GOOD["modes"][:2]}
    assert "1 of 3 modes overdamped" in judge(gone, START_HZ, cfg["adopt"], band)["reasons"][0]


# ---- against the server ---------------------------------------------------------------------
LATE_S = 0.005  # a cabin IMU 5 ms late: 18 degrees at 10 Hz, which eq. 5 cannot produce


@pytest.fixture(scope="module")
def recordings(tmp_path_factory):
    """`twin ident synth` of Table 1 (4 to 13 Hz on actuator 1, default noise) and a copy
    whose cabin IMU columns are ``LATE_S`` late; and the ident config that made them."""
    from twin.interchange import read_csv, write_csv

    tmp = tmp_path_factory.mktemp("adopt-recordings")
    text = (ROOT / "config" / "ident.toml").read_text()
    for key, value in {"f_start_hz": 4.0, "f_stop_hz": 13.0}.items():  # keys of [plan]
        text = re.sub(rf"^{key} = \S+", f"{key} = {value}", text, count=1, flags=re.M)
    cfg = tmp / "ident.toml"
    cfg.write_text(text)
    good = tmp / "synth-good.csv"
    subprocess.run([sys.executable, "-m", "twin.cli", "ident", "synth", str(good),
                    "--actuator", "1", "--config", str(cfg)], cwd=ROOT, env=ENV, check=True,
                   capture_output=True, timeout=300)
    cols = dict(read_csv(good).columns)
    k = int(round(LATE_S / (cols["t"][1] - cols["t"][0])))
    for c in ("cabin_ax", "cabin_ay", "cabin_az"):
        cols[c] = np.concatenate([np.full(k, cols[c][0]), cols[c][:-k]])
    late = write_csv(tmp / "synth-late-imu.csv", cols)
    return {"good": good, "late": late, "config": cfg}


def upload(served, path) -> str:
    with open(path, "rb") as fh:
        r = served.client.post("/api/recordings", files={"file": (path.name, fh, "text/csv")})
    assert r.status_code in (200, 201), r.text
    return path.name


def recording_run(served, name: str) -> dict:
    r = served.client.post("/api/ident/runs", json={"source": "recording", "recording": name,
                                                    "actuator": "1"})
    assert r.status_code == 202, r.text
    run = wait_run(served, r.json()["id"])
    assert run["status"] == "done", run["error"]
    return run


def cli_fit(path, cfg) -> dict:
    cli = subprocess.run([sys.executable, "-m", "twin.cli", "ident", "fit", str(path), "--json",
                          "--config", str(cfg)], cwd=ROOT, env=ENV, capture_output=True,
                         text=True, timeout=300)
    assert cli.returncode == 0, cli.stderr
    return json.loads(cli.stdout)


@pytest.mark.integration
def test_an_unusable_fit_is_refused_and_adopted_only_when_forced(served, recordings):
    """A recording whose cabin IMU is 5 ms late: the fit converges, but its chi2/dof says
    the model does not describe the data; 409 with the reasons, 201 only with force,
    and both the version's note and the run say it was forced."""
    start = version_in_force(served)
    run = recording_run(served, upload(served, recordings["late"]))
    res = run["result"]
    print(f"\nrun {run['id']} (cabin IMU {LATE_S * 1e3:g} ms late): usable {res['usable']}, "
          f"chi2/dof {res['fit']['chi2_per_dof']:.3g}:\n  " + "\n  ".join(res["unusable_reasons"]))
    assert res["usable"] is False and res["unusable_reasons"]
    assert res["unusable_reasons"][0].startswith("chi2/dof ")
    listed = next(x for x in served.anonymous.get("/api/ident/runs").json()
                  if x["id"] == run["id"])
    assert listed["result"]["usable"] is False

    refused = served.client.post(res["adopt_url"])
    assert refused.status_code == 409
    detail = refused.json()["detail"]
    assert detail.startswith(f"run {run['id']}: its fit is not usable (")
    assert all(reason in detail for reason in res["unusable_reasons"])
    assert '{"force": true}' in detail
    assert served.client.post(res["adopt_url"], json={"force": False}).status_code == 409
    assert served.client.post(res["adopt_url"], json={"force": "please"}).status_code == 422
    assert served.client.post(res["adopt_url"], json={"forse": True}).status_code == 422
    assert served.anonymous.post(res["adopt_url"], json={"force": True}).status_code == 401
    assert version_in_force(served) == start          # nothing changed

    forced = served.client.post(res["adopt_url"], json={"force": True})
    assert forced.status_code == 201, forced.text
    body = forced.json()
    assert body["forced"] is True and body["run"] == run["id"]
    assert body["version"] > start and version_in_force(served) == body["version"]
    assert "forced" in body["note"] and res["unusable_reasons"][0] in body["note"]
    kept = served.anonymous.get(f"/api/params/versions/{body['version']}").json()
    assert kept["note"] == body["note"]
    adopted = served.anonymous.get(f"/api/ident/runs/{run['id']}").json()["info"]["adopted"]
    assert adopted[-1]["version"] == body["version"] and adopted[-1]["forced"] is True
    assert adopted[-1]["reasons"] == res["unusable_reasons"]
    served.client.post(f"/api/params/versions/{start}/activate")
    out = cli_fit(recordings["late"], recordings["config"])
    assert out["usable"] is False and out["unusable_reasons"] == res["unusable_reasons"]


@pytest.mark.integration
def test_a_usable_fit_is_adopted_without_force(served, recordings):
    """The same recording with its IMU on time: usable, adopted with no body, not forced;
    `twin ident fit --json` of the file says usable too."""
    start = version_in_force(served)
    run = recording_run(served, upload(served, recordings["good"]))
    res = run["result"]
    print(f"\nrecording run: usable {res['usable']}, chi2/dof {res['fit']['chi2_per_dof']:.3g}")
    assert res["usable"] is True and res["unusable_reasons"] == []
    adopted = served.client.post(res["adopt_url"])
    assert adopted.status_code == 201, adopted.text
    assert adopted.json()["forced"] is False and "forced" not in adopted.json()["note"]
    assert version_in_force(served) == adopted.json()["version"] > start
    info = served.anonymous.get(f"/api/ident/runs/{run['id']}").json()["info"]
    assert info["adopted"][-1]["forced"] is False
    served.client.post(f"/api/params/versions/{start}/activate")
    out = cli_fit(recordings["good"], recordings["config"])
    assert out["usable"] is True and out["unusable_reasons"] == []
