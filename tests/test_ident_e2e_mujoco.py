"""Integration test, end to end across processes: identify the bearing on a car whose
mechanics the twin does not share, put the result into force, and check the twin against
the car afterwards.

``twin serve --scenario standstill --plant mujoco`` (the embedded emulator's car built in
MuJoCo from the parameter file, free sledge; real uvicorn, real zenoh on loopback), the
server started from a set 10 % too soft and 20 % too damped. A live identification run on
both actuators around the three modes (about 5.5, 11.3 and 11.7 Hz), the sledge IMU in
the fit: c within 2 % and d within 5 % of the plant's (the parameter file's), judged
usable, adopted without force. Then a recording of the bus while a second run plays
held-out frequencies between the modes, and its gap diagnosis (``POST /api/gap``, the
adopted set in force): verdict ``none``, the residual at its noise floor; against the
starting set the same recording is not.

The MuJoCo plant runs about 2 times real time on the shared test machine, so the
emulator runs at 2 x; a few minutes in all. ``pytest -m integration -s`` prints the
figures.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from server_helpers import ServedTwin, live_run_server_config, wait_run

pytestmark = pytest.mark.integration

CAR = "rottweil/car1"
C_KEY, D_KEY = "bearing.c_Nm_per_rad", "bearing.d_Nms_per_rad"
# a point on each side of every peak: the fit takes the measured peaks (a parabola
# through three neighbouring steps) as its first estimate of the modes, and with only
# 5.2, 5.6, 11.0, 11.4 and 11.8 Hz the first mode's "peak" was drawn through 5.2, 5.6 and
# 11 Hz: from the 10 % soft start the fit ran off (chi2/dof 1e5, judged unusable), from
# the plant's own set it stayed (chi2/dof 1.0); on this grid it lands from the soft start
IDENT_HZ = [4.8, 5.2, 5.6, 6.0, 10.8, 11.1, 11.4, 11.7, 12.0]
HELD_OUT_HZ = [7.0, 9.5]     # the recording diagnosed afterwards: between the modes
START_C, START_D = 0.9, 1.2  # the server's starting set against the plant's
# a diagnosis against the starting set searches every candidate and pair: 46 s on an
# idle machine, past the client's 60 s in a loaded CI run
GAP_TIMEOUT_S = 600.0


def plant_params():
    from twin import params as params_mod
    return params_mod.load()


def mujoco_ready() -> str | None:
    """Why the pieces this test needs are missing, or None."""
    try:
        import mujoco  # noqa: F401
    except ImportError:
        return "mujoco is not installed"
    from twin.server.ident_analysis import estimate_accepts_sledge
    if not estimate_accepts_sledge():
        return "twin.ident.correlation.estimate takes no sledge= yet (the base-excitation fit)"
    return None




def start_run(served, freqs) -> str:
    r = served.client.post("/api/ident/runs", json={
        "car": CAR, "actuator": "both", "frequencies_hz": freqs, "amplitude_N": 200.0})
    assert r.status_code == 202, r.text
    return r.json()["id"]


@pytest.mark.skipif(mujoco_ready() is not None, reason=str(mujoco_ready()))
def test_identify_adopt_and_close_the_gap_on_the_mujoco_plant(tmp_path):
    truth = plant_params()
    c_true, d_true = np.array(truth[C_KEY]), np.array(truth[D_KEY])
    t0 = time.monotonic()
    with ServedTwin(tmp_path, scenario="standstill", speed=2.0, viser=False,
                    extra=("--config", live_run_server_config(tmp_path), "--plant", "mujoco"),
                    ready_timeout_s=180.0) as served:
        served.wait_for_car(CAR, samples=2000, timeout_s=120.0)
        r = served.client.put("/api/params", json={
            "values": {C_KEY: (START_C * c_true).tolist(), D_KEY: (START_D * d_true).tolist()},
            "note": "the identification's start, off the plant"})
        assert r.status_code in (200, 201), r.text

        run = wait_run(served, start_run(served, IDENT_HZ), 600)
        assert run["status"] == "done", run["error"]
        res = run["result"]
        values = res["adoptable_values"]
        c_err = np.array(values[C_KEY]) / c_true - 1
        d_err = np.array(values[D_KEY]) / d_true - 1
        print(f"\nidentification on the MuJoCo plant ({len(IDENT_HZ)} steps x 2 actuators, "
              f"{run['info']['plan']['duration_s']} s of sensor time, "
              f"{time.monotonic() - t0:.0f} s wall so far): c/c_plant - 1 = "
              f"{np.round(c_err, 4)}, d/d_plant - 1 = {np.round(d_err, 4)}, chi2/dof "
              f"{res['fit']['chi2_per_dof']:.3g}, usable {res['usable']} "
              f"{res['unusable_reasons']}, sledge IMU {run['info'].get('sledge_imu')}")
        assert run["info"]["sledge_imu"] is True
        assert np.all(np.abs(c_err) < 0.02) and np.all(np.abs(d_err) < 0.05)
        assert res["usable"] is True, res["unusable_reasons"]
        adopted = served.client.post(res["adopt_url"])
        assert adopted.status_code == 201, adopted.text
        assert adopted.json()["forced"] is False
        in_force = served.anonymous.get("/api/params").json()
        assert in_force["version"] == adopted.json()["version"]

        r = served.client.post("/api/recordings/start", json={"name": "after-adopt.mcap"})
        assert r.status_code == 201, r.text
        try:
            held = wait_run(served, start_run(served, HELD_OUT_HZ), 600)
        finally:
            stop = served.client.post("/api/recordings/stop")
        assert stop.status_code == 200, stop.text
        assert held["status"] == "done", held["error"]
        r = served.client.post("/api/gap", json={"recording": "after-adopt.mcap"},
                               timeout=GAP_TIMEOUT_S)
        assert r.status_code == 200, r.text
        gap = r.json()
        print(f"recording: dropped {stop.json()['dropped']}, filled {gap['filled']}")
        print(f"gap diagnosis of {gap['duration_s']:.0f} s recorded with version "
              f"{gap['server']['params_version']} in force: verdict {gap['verdict']}, "
              f"{gap['description']!r}; {time.monotonic() - t0:.0f} s wall in all")
        assert gap["server"]["params_version"] == adopted.json()["version"]
        assert gap["verdict"] == "none", gap["description"]
        # the control: the same recording against the starting set is not at the floor
        start = adopted.json()["version"] - 1
        assert served.client.post(f"/api/params/versions/{start}/activate").status_code == 200
        t_gap = time.monotonic()
        before = served.client.post("/api/gap", json={"recording": "after-adopt.mcap"},
                                    timeout=GAP_TIMEOUT_S).json()
        print(f"the same recording against the starting set (version {start}): verdict "
              f"{before['verdict']}, {before['description']!r} "
              f"({time.monotonic() - t_gap:.0f} s wall)")
        assert before["verdict"] != "none"
