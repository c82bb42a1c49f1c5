"""Identification runs of the server (twin.server.ident_runs) against the real emulator.

A ``twin emulate --scenario standstill --speed 5`` process is the hub on a free loopback
port (path_helpers); the test process opens its own zenoh session, runs an
:class:`IdentRunManager` on it and watches the car's streams itself. The demo scenario
(whose car rides) serves the travelling-car case. Figures print with ``pytest -s``.

What the emulator's plant is: the free-sledge 9-DOF car (the sledge rides on its guide
rollers), not the fit's model (sledge at rest). The run collects the sledge IMU and the
fit takes the sledge's measured motion as an input, so the fitted c is the plant's
(Table 1) and the fitted first mode the sledge-at-rest model's 5.50 Hz, while the cabin's
measured response peaks at the free plant's 4.706 Hz.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from path_helpers import DEMO, ENV, ROOT, cleanup, hub_endpoint, twin

from twin.bus import wire
from twin.bus.keys import CarKeys
from twin.bus.session import load_bus_config, open_session
from twin.errors import InputError
from twin.ident.config import load_config
from twin.ident.fit import C_KEY, D_KEY
from twin.server.ident_runs import IdentRunManager, RunConflict, UnknownRunError

STANDSTILL = ROOT / "config" / "scenarios" / "standstill.toml"
CAR = "rottweil/car1"
KEYS = CarKeys("rottweil", "car1")
SPEED = "5"
# at --speed 5 the default 0.5 s of wall time ahead is 2.5 s of sensor time; the shared
# test machine stalls processes for up to 0.8 s (measured): 1 s ahead spares replays
RUN_CFG = {"min_lead_wall_s": 1.0}
FINAL = ("done", "failed", "aborted")


class Watch:
    """The test's own view of one stream: (arrival wall time, sample times ns, rows)."""

    def __init__(self, session, key: str):
        self.lock = threading.Lock()
        self.items: list[tuple[float, np.ndarray, np.ndarray]] = []
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, sample):
        b = wire.decode(bytes(sample.payload.to_bytes()))
        with self.lock:
            self.items.append((time.monotonic(), b.times_ns(), b.data.copy()))

    def series(self, since_wall: float = -np.inf):
        with self.lock:
            items = [it for it in self.items if it[0] >= since_wall]
        if not items:
            return np.empty(0, np.int64), np.empty((0, 1))
        return (np.concatenate([it[1] for it in items]),
                np.concatenate([it[2] for it in items]))

    def newest_ns(self) -> int:
        with self.lock:
            return int(self.items[-1][1][-1])

    def wait(self, cond, timeout_s: float, what: str):
        limit = time.monotonic() + timeout_s
        while time.monotonic() < limit:
            with self.lock:
                last = self.items[-1][2] if self.items else None
            if last is not None and cond(last):
                return
            time.sleep(0.01)
        raise AssertionError(f"no {what} within {timeout_s} s")

    def close(self):
        self.sub.undeclare()


def quiet_params():
    from twin import params as params_mod
    return params_mod.load()


def wait_final(mgr, run_id, timeout_s: float, on_poll=None) -> dict:
    limit = time.monotonic() + timeout_s
    while time.monotonic() < limit:
        r = mgr.get(run_id)
        if on_poll is not None:
            on_poll(r)
        if r["status"] in FINAL:
            return r
        time.sleep(0.02)
    raise AssertionError(f"run {run_id} not finished within {timeout_s} s: {mgr.get(run_id)}")


def start_emulator(scenario):
    hub = hub_endpoint()
    em = twin("emulate", "--scenario", scenario, "--hub", hub, "--speed", SPEED,
              name="twin emulate")
    em.wait_line("twin emulate:")
    return hub, em


@pytest.fixture(scope="module")
def standstill():
    """The standstill car at --speed 5, a session on its hub and a manager."""
    em = session = mgr = None
    try:
        hub, em = start_emulator(STANDSTILL)
        session = open_session(load_bus_config().with_hub(hub))
        params = quiet_params()
        mgr = IdentRunManager(session, lambda: params, load_config(), None, RUN_CFG)
        yield session, mgr, params, em
    finally:
        if mgr is not None:
            mgr.close()
        if session is not None:
            session.close()
        cleanup(em)


@pytest.mark.integration
def test_a_run_on_a_travelling_car_fails_with_a_clear_error():
    em = session = mgr = watch = None
    try:
        hub, em = start_emulator(DEMO)
        session = open_session(load_bus_config().with_hub(hub))
        watch = Watch(session, KEYS.travel)
        watch.wait(lambda rows: np.abs(rows[:, 1]).max() > 0.5, 30, "a ride")
        params = quiet_params()
        mgr = IdentRunManager(session, lambda: params, load_config(), None)
        t = time.monotonic()
        run = mgr.start({"car": CAR, "actuator": "1", "frequencies_hz": [5.0]})
        r = wait_final(mgr, run["id"], 20)
        took = time.monotonic() - t
    finally:
        if mgr is not None:
            mgr.close()
        if watch is not None:
            watch.close()
        if session is not None:
            session.close()
        cleanup(em)
    print(f"\ntravelling car: {r['status']} after {took:.2f} s wall: {r['error']}")
    assert r["status"] == "failed" and "travel" in r["error"]
    assert took < 10


@pytest.mark.parametrize("request_, field", [
    ({"car": CAR, "actuator": "3"}, "actuator"),
    ({"car": "car1", "frequencies_hz": [5.0]}, "car"),
    ({"car": "rott weil/car1", "frequencies_hz": [5.0]}, "car"),
    ({"actuator": "1", "frequencies_hz": [5.0]}, "car"),
    ({"car": CAR, "frequencies_hz": []}, "frequencies_hz"),
    ({"car": CAR, "frequencies_hz": 5.0}, "frequencies_hz"),
    ({"car": CAR, "frequencies_hz": [5.0, -1.0]}, "frequencies_hz[1]"),
    ({"car": CAR, "frequencies_hz": [5.0, 300.0]}, "frequencies_hz[1]"),
    ({"car": CAR, "frequencies_hz": ["5"]}, "frequencies_hz[0]"),
    ({"car": CAR, "frequencies_hz": [5.0, 5.0]}, "frequencies_hz"),
    ({"car": CAR, "frequencies_hz": [5.0],
      "plan": {"f_start_hz": 1, "f_stop_hz": 2, "f_step_hz": 1}}, "frequencies_hz"),
    ({"car": CAR, "plan": {"f_start_hz": 5, "f_stop_hz": 4, "f_step_hz": 0.5}},
     "plan.f_stop_hz"),
    ({"car": CAR, "plan": {"f_start_hz": 5, "f_stop_hz": 6}}, "plan.f_step_hz"),
    ({"car": CAR, "plan": {"f_start_hz": 5, "f_stop_hz": 6, "f_step_hz": 0}},
     "plan.f_step_hz"),
    ({"car": CAR, "plan": {"f_start_hz": 1, "f_stop_hz": 100, "f_step_hz": 0.01}}, "plan"),
    ({"car": CAR, "frequencies_hz": [5.0], "amplitude_N": -5}, "amplitude_N"),
    ({"car": CAR, "frequencies_hz": [5.0], "amplitude_N": True}, "amplitude_N"),
    ({"car": CAR, "frequencies_hz": [5.0], "amplitude_N": 900.0}, "amplitude_N"),
    ({"car": CAR, "source": "file"}, "source"),
    ({"car": CAR, "frequencies_hz": [5.0], "freqs": [1]}, "freqs"),
    ({"source": "recording"}, "recording"),
    ({"source": "recording", "recording": "../x.csv"}, "recording"),
    ({"source": "recording", "recording": "missing.csv"}, "recording"),
    ({"source": "recording", "recording": "x.csv", "frequencies_hz": [5.0]},
     "frequencies_hz"),
    ({"car": CAR, "frequencies_hz": [5.0], "recording": "x.csv"}, "recording"),
])
def test_bad_requests_name_the_field(tmp_path, request_, field):
    (tmp_path / "x.csv").write_text("t,f1\n0,0\n0.001,0\n")
    mgr = IdentRunManager(object(), quiet_params, load_config(), tmp_path)
    with pytest.raises(InputError) as exc:
        mgr.start(request_)
    assert str(exc.value).startswith(field + ":"), str(exc.value)
    assert mgr.list() == []


def test_requests_that_need_what_the_server_lacks(tmp_path):
    mgr = IdentRunManager(None, quiet_params, load_config(), None)
    with pytest.raises(InputError, match="^source: 'live' needs the bus"):
        mgr.start({"car": CAR, "frequencies_hz": [5.0]})
    with pytest.raises(InputError, match="^recording: this server keeps no recordings"):
        mgr.start({"source": "recording", "recording": "x.csv"})
    with pytest.raises(UnknownRunError):
        mgr.get("r99")
    with pytest.raises(UnknownRunError):
        mgr.abort("r99")
    with pytest.raises(InputError, match="lead_s"):
        IdentRunManager(None, quiet_params, load_config(), None, {"lead_s": -1})
    with pytest.raises(InputError, match="unknown key 'ident_runs.leads'"):
        IdentRunManager(None, quiet_params, load_config(), None, {"leads": 1})


def test_run_settings_live_in_the_server_config_only(tmp_path):
    """No value of [ident_runs] in code: a server config without one is refused naming
    the file and the key, and a changed value is the one a manager runs with."""
    from twin.server.config import default_path
    from twin.server.config import load_config as load_server_config
    text = default_path().read_text()
    missing = tmp_path / "missing.toml"
    missing.write_text(re.sub(r"^max_replays = .*$", "", text, count=1, flags=re.M))
    with pytest.raises(InputError, match=r"missing\.toml.*ident_runs\.max_replays"):
        load_server_config(missing)
    changed = tmp_path / "changed.toml"
    changed.write_text(re.sub(r"^max_replays = .*$", "max_replays = 7", text, count=1,
                              flags=re.M))
    assert load_server_config(changed)["ident_runs"]["max_replays"] == 7


SYNTH_PLAN = {"f_start_hz": 4.0, "f_stop_hz": 13.0, "f_step_hz": 0.5}


@pytest.mark.integration
def test_recording_runs_on_a_synth_csv_and_its_mcap(tmp_path, params):
    """`twin ident synth` (4 to 13 Hz, actuator 1, default noise) as a stored CSV and as
    the MCAP `twin recording import` makes of it: both done, c and d of Table 1."""
    from twin.record.csv_io import import_csv

    text = (ROOT / "config" / "ident.toml").read_text()
    for key, value in SYNTH_PLAN.items():  # keys of [plan] only
        text = re.sub(rf"^{key} = \S+", f"{key} = {value}", text, count=1, flags=re.M)
    cfg_path = tmp_path / "ident.toml"
    cfg_path.write_text(text)
    rec_dir = tmp_path / "recordings"
    rec_dir.mkdir()
    out = rec_dir / "synth.csv"
    t = time.monotonic()
    subprocess.run([sys.executable, "-m", "twin.cli", "ident", "synth", str(out), "--actuator",
                    "1", "--config", str(cfg_path)], cwd=ROOT, env=ENV, check=True,
                   capture_output=True, timeout=300)
    synth_s = time.monotonic() - t
    import_csv(out, rec_dir / "synth.mcap", KEYS)
    mgr = IdentRunManager(None, quiet_params, load_config(), rec_dir)
    results = {}
    for name in ("synth.csv", "synth.mcap"):
        t = time.monotonic()
        body = {"source": "recording", "recording": name, "actuator": "1"}
        if name.endswith(".mcap"):
            body["car"] = CAR
        run = mgr.start(body)
        assert run["status"] == "queued" and run["progress"]["of"] == 3
        stages: set = set()
        r = wait_final(mgr, run["id"], 120,
                       lambda r, stages=stages: stages.add(r["progress"].get("stage")))
        assert r["status"] == "done", r["error"]
        json.dumps(r, allow_nan=False)
        assert stages <= {None, "reading", "estimating", "fitting"}
        assert r["progress"] == {"step": 3, "of": 3, "f_hz": None, "stage": "fitting"}
        results[name] = (r, time.monotonic() - t)
    for name, (r, wall) in results.items():
        c = np.array(r["result"]["adoptable_values"][C_KEY]) / params[C_KEY]
        d = np.array(r["result"]["adoptable_values"][D_KEY]) / params[D_KEY]
        print(f"\n{name}: {len(r['result']['responses'][0]['f_hz'])} steps, "
              f"{r['info']['duration_s']} s of data, run {wall:.1f} s wall (synth "
              f"{synth_s:.1f} s): c/c(Table 1) - 1 = {np.round(c - 1, 5)}, "
              f"d/d(Table 1) - 1 = {np.round(d - 1, 4)}")
        assert np.all(np.abs(c - 1) < 0.005) and np.all(np.abs(d - 1) < 0.05)
        assert r["result"]["fitted"][0]["actuator"] == 1
    csv_c = results["synth.csv"][0]["result"]["adoptable_values"][C_KEY]
    mcap_c = results["synth.mcap"][0]["result"]["adoptable_values"][C_KEY]
    assert np.allclose(csv_c, mcap_c, rtol=1e-6)


@pytest.mark.integration
def test_live_run_fits_the_first_mode(standstill):
    """Three steps around the emulator's first mode on actuator 1: done, every step seen,
    the fitted first mode at the plant's, c_alpha where the plant puts it."""
    from twin.model.car import CarModel
    from twin.model.linear import linearize

    session, mgr, params, _ = standstill
    t0 = time.monotonic()
    run = mgr.start({"car": CAR, "actuator": "1", "frequencies_hz": [4.7, 5.5, 6.0],
                     "amplitude_N": 200.0, "source": "live"})
    assert run["status"] == "queued" and run["progress"] == {"step": 0, "of": 3, "f_hz": None}
    with pytest.raises(RunConflict, match="rottweil/car1"):
        mgr.start({"car": CAR, "actuator": "2", "frequencies_hz": [5.0]})
    seen = {}
    statuses = []

    def poll(r):
        if not statuses or statuses[-1] != r["status"]:
            statuses.append(r["status"])
        if r["status"] == "running" and r["progress"]["step"]:
            seen[r["progress"]["step"]] = r["progress"]["f_hz"]

    r = wait_final(mgr, run["id"], 120, poll)
    wall = time.monotonic() - t0
    assert r["status"] == "done", r["error"]
    assert seen == {1: 4.7, 2: 5.5, 3: 6.0}
    assert statuses[-1] == "done" and "running" in statuses
    assert r["progress"]["step"] == 3 and r["started_utc"] and r["finished_utc"]
    res = r["result"]
    assert [x["actuator"] for x in res["responses"]] == [1]
    f_meas = np.array(res["responses"][0]["f_hz"])
    assert np.allclose(f_meas, [4.7, 5.5, 6.0], atol=1e-3)
    fitted = res["fitted"][0]
    f_fit = np.array(fitted["f_hz"])
    assert fitted["actuator"] == 1 and len(f_fit) > 100 and np.all(np.diff(f_fit) > 0)
    at = np.searchsorted(f_fit, f_meas)  # the measured frequencies are on the fitted grid
    assert np.allclose(f_fit[at], f_meas)
    G = np.array(res["responses"][0]["ay"]) @ [1, 1j]
    H = (np.array(fitted["ay"]) @ [1, 1j])[at]
    misfit = np.abs(H - G) / np.abs(G)
    c = np.array(res["fit"]["params"]["c_alpha"]) / params[C_KEY][0]
    f1 = res["fit"]["modes"][0]["f_hz"]
    plant_f1 = linearize(CarModel(params, "free")).modes()[0].f_hz
    values = mgr.adoptable_values(run["id"])
    assert set(values) == {C_KEY, D_KEY} and len(values[C_KEY]) == 3
    assert values[C_KEY][0] == pytest.approx(res["fit"]["params"]["c_alpha"])
    assert json.loads(json.dumps(r, allow_nan=False)) == r  # strict JSON, as the API sends
    assert mgr.list()[0]["result"]["params"] == res["fit"]["params"]
    assert "responses" not in mgr.list()[0]["result"]
    print(f"\nlive run, 3 steps on actuator 1 at --speed {SPEED}: {r['info']['plan']['duration_s']}"
          f" s of sensor time in {wall:.1f} s wall (run thread {r['info']['wall_s']} s), "
          f"underruns {r['info']['underruns']}, replays {r['info']['replays']}, "
          f"largest data gap "
          f"{r['info'].get('max_data_gap_wall_s')} s wall, start correction "
          f"{r['info'].get('start_correction_samples')} samples\n"
          f"fitted first mode {f1:.4f} Hz, the emulator's plant {plant_f1:.4f} Hz; "
          f"c/c(Table 1) = {np.round(np.array(values[C_KEY]) / params[C_KEY], 3)}, "
          f"d/d(Table 1) = {np.round(np.array(values[D_KEY]) / params[D_KEY], 3)}; "
          f"|H - G| / |G| in ay {np.round(misfit, 3)}")
    # the sledge IMU in the fit: the bearing's own c (Table 1, the plant's), and the
    # fitted model's first mode is the sledge-at-rest one, not the free plant's
    twin_f1 = linearize(CarModel(params)).modes()[0].f_hz
    assert abs(f1 / twin_f1 - 1) < 0.01
    assert abs(c - 1) < 0.01
    # ``fitted`` is the prediction with the run's measured inputs (the sledge's motion,
    # the idle force): at the steps it meets what was measured
    assert np.all(misfit < 0.02), f"fitted curve off the measured ay by {misfit}"


JUMPS_HZ = [5.5, 9.5, 12.0]


def measured_steps(r) -> list[float]:
    return [round(f, 3) for x in (r["result"] or {}).get("responses", []) for f in x["f_hz"]]


@pytest.mark.integration
def test_live_run_with_frequency_jumps_measures_every_step(standstill):
    """Steps far apart in frequency: every one in the responses. The emulator's drive
    rings after the ramp in of the 9.5 Hz and 12 Hz steps (measured force 1 to 3 % above
    its steady amplitude): the detection of steps in the data took that for the hold
    and dropped both steps (done, with 5.5 Hz alone); the run's own windows keep them."""
    _, mgr, _, _ = standstill
    t0 = time.monotonic()
    run = mgr.start({"car": CAR, "actuator": "1", "frequencies_hz": JUMPS_HZ,
                     "amplitude_N": 200.0})
    r = wait_final(mgr, run["id"], 120)
    wall = time.monotonic() - t0
    info = r["info"]
    print(f"\nlive run {JUMPS_HZ} Hz at --speed {SPEED}: {r['status']} in {wall:.1f} s wall, "
          f"steps measured {measured_steps(r)}, underruns {info.get('underruns')}, replays "
          f"{info.get('replays')}, largest data gap {info.get('max_data_gap_wall_s')} s wall, "
          f"windows {[(w['f_hz'], w['amplitude_N']) for w in info.get('windows', [])]}")
    assert r["status"] == "done", r["error"]
    assert measured_steps(r) == JUMPS_HZ
    # the plan's periods: max(8, ceil(2 s x f))
    assert r["result"]["responses"][0]["n_periods"] == [11, 19, 24]
    assert sorted(w["f_hz"] for w in info["windows"]) == JUMPS_HZ
    if info["max_data_gap_wall_s"] < RUN_CFG["min_lead_wall_s"]:  # not overloaded
        assert info["replays"] == 0 and info["underruns"] == 0, info.get("disturbed")


class Staller:
    """A helper process that stops this process (SIGSTOP) for ``stall_s`` at the given
    wall times after :meth:`start`, as a loaded machine stalls a server: the tower plays
    on meanwhile. It always sends SIGCONT after a stop; :meth:`close` ends it."""

    def __init__(self, stall_s: float, at_s: list[float]):
        self.code = (
            "import os, signal, time\n"
            f"pid, t0 = {os.getpid()}, time.monotonic()\n"
            f"for at in {at_s!r}:\n"
            "    time.sleep(max(at - (time.monotonic() - t0), 0))\n"
            "    os.kill(pid, signal.SIGSTOP)\n"
            f"    time.sleep({stall_s})\n"
            "    os.kill(pid, signal.SIGCONT)\n")
        self.p = None

    def start(self):
        self.p = subprocess.Popen([sys.executable, "-c", self.code])

    def close(self):
        if self.p is not None:
            if self.p.poll() is None:
                self.p.kill()
            self.p.wait(timeout=5)
            os.kill(os.getpid(), signal.SIGCONT)  # (a no-op unless it died mid-stall)


@pytest.mark.integration
def test_a_live_run_survives_stalls_of_its_process(standstill):
    """The server's process stalled 0.8 s (the longest gap measured on the shared test
    machine) four times during the run, with the default 0.5 s of wall time ahead: the
    first stall drains the tower's queue (one step played again), then the lead covers
    the longest stall seen and later ones pass. Before, each stall disturbed a step
    (replayed at the end, and failed once one was hit twice)."""
    session, _, params, _ = standstill
    mgr = IdentRunManager(session, lambda: params, load_config(), None)  # the defaults
    staller = Staller(0.8, [1.5, 3.5, 5.5, 7.5])
    try:
        staller.start()
        run = mgr.start({"car": CAR, "actuator": "1", "frequencies_hz": JUMPS_HZ,
                         "amplitude_N": 200.0})
        r = wait_final(mgr, run["id"], 120)
    finally:
        staller.close()
        mgr.close()
    info = r["info"]
    print(f"\nfour 0.8 s stalls at --speed {SPEED}: {r['status']} {r['error'] or ''}, "
          f"steps measured {measured_steps(r)}, underruns {info.get('underruns')}, replays "
          f"{info.get('replays')} {info.get('disturbed')}, largest data gap "
          f"{info.get('max_data_gap_wall_s')} s wall, lead {info.get('lead_samples')} "
          "samples")
    assert r["status"] == "done", r["error"]
    assert measured_steps(r) == JUMPS_HZ
    assert info["max_data_gap_wall_s"] > 0.7   # the stalls happened
    # fewer replays than stalls: the lead grew after the first (a busy machine adds
    # stalls of its own, so more than the one replay of a quiet run is possible)
    assert info["replays"] < 4


def force_watch_run(session, mgr, actuator: int, freqs):
    watch = Watch(session, KEYS.actuator_state(actuator))
    run = mgr.start({"car": CAR, "actuator": str(actuator), "frequencies_hz": freqs,
                     "amplitude_N": 200.0})
    watch.wait(lambda rows: np.abs(rows[:, 0]).max() > 150, 30, "force above 150 N")
    return watch, run


@pytest.mark.integration
def test_abort_ramps_to_zero_and_a_later_run_is_accepted(standstill):
    session, mgr, _, em = standstill
    watch, run = force_watch_run(session, mgr, 2, [5.0, 6.0])
    try:
        t_wall = time.monotonic()
        t_abort = watch.newest_ns()
        r = mgr.abort(run["id"])
        abort_wall = time.monotonic() - t_wall
        assert r["status"] == "aborted" and r["error"] is None
        time.sleep(0.3)
        t, rows = watch.series()
        after = t > t_abort
        loud = np.flatnonzero(after & (np.abs(rows[:, 0]) >= 3.0))
        quiet_s = (t[loud[-1]] - t_abort) * 1e-9 if loud.size else 0.0
        before = np.abs(rows[(t <= t_abort) & (t > t_abort - 300_000_000), 0]).max()
        em.wait_line("abort: ABORT", 5)
        em.wait_line("abort: reset", 5)
        # a later run is accepted and drives the actuator again (the tower was reset)
        again = mgr.start({"car": CAR, "actuator": "2", "frequencies_hz": [5.0],
                           "amplitude_N": 200.0})
        since = time.monotonic()
        watch.wait(lambda rows: np.abs(rows[:, 0]).max() > 150, 30, "force after the reset")
        later = mgr.abort(again["id"])
        assert later["status"] == "aborted"
    finally:
        watch.close()
    _, rows2 = watch.series(since)
    print(f"\nabort: force {before:.0f} N before, below 3 N {quiet_s:.3f} s of sensor time "
          f"after the abort (tower ramp 0.5 s from 800 N); abort() returned after "
          f"{abort_wall:.2f} s wall; the force at the reset "
          f"{r['info']['abort']['force_at_reset_N']}; the next run drove "
          f"{np.abs(rows2[:, 0]).max():.0f} N")
    assert before > 150
    assert quiet_s < 0.5 + 0.3
    assert all(v < 5.0 for v in r["info"]["abort"]["force_at_reset_N"].values())


@pytest.mark.integration
def test_an_abort_by_someone_else_fails_the_run_clearly(standstill):
    """The tower refuses commands after an operator's abort: the run fails, no hang."""
    session, mgr, _, _ = standstill
    watch, run = force_watch_run(session, mgr, 1, [5.0, 6.0])
    try:
        t = time.monotonic()
        session.put(KEYS.abort, b"abort")
        r = wait_final(mgr, run["id"], 20)
        took = time.monotonic() - t
    finally:
        session.put(KEYS.abort, b"reset")
        watch.close()
    print(f"\noperator abort: run {r['status']} {took:.2f} s wall later: {r['error']}")
    assert r["status"] == "failed"
    assert "does not follow" in r["error"] and "aborted on" in r["error"]
    assert took < 10


@pytest.mark.integration
def test_commands_beyond_the_force_limit_fail_the_run(standstill):
    """900 N against the tower's 800 N limit (the manager's own check of it lifted): the
    tower refuses the batches above it, the run fails saying so instead of hanging."""
    session, _, params, em = standstill
    mgr = IdentRunManager(session, lambda: params, load_config(), None,
                          {**RUN_CFG, "max_amplitude_N": 1000.0})
    t = time.monotonic()
    run = mgr.start({"car": CAR, "actuator": "1", "frequencies_hz": [5.0],
                     "amplitude_N": 900.0})
    r = wait_final(mgr, run["id"], 30)
    took = time.monotonic() - t
    em.wait_line("refused: force limit", 5)
    mgr.close()
    print(f"\nforce limit: run {r['status']} {took:.2f} s wall after the start: {r['error']}")
    assert r["status"] == "failed" and "force or frequency limit" in r["error"]
    assert took < 20


@pytest.mark.integration
def test_live_run_near_the_upper_modes_takes_the_idle_loop_for_what_it_is(standstill):
    """Actuator 1 at 11 and 11.5 Hz, near the second and third modes: the idle drive 2,
    commanded zero, answers the stroke by back-EMF with 5 % of the driven force at the
    step's frequency. The recordings' rule (idle RMS at most 5 % of the active) failed
    the run ("both actuators active at once"); the live run knows it commanded zero and
    checks only what the idle force does besides its loop's answer."""
    _, mgr, _, _ = standstill
    run = mgr.start({"car": CAR, "actuator": "1", "frequencies_hz": [11.0, 11.5],
                     "amplitude_N": 200.0})
    r = wait_final(mgr, run["id"], 120)
    idle = r["info"].get("idle", [])
    shares = [(x["f_hz"], x["idle_answer_rel"], x["idle_rest_rel"]) for x in idle]
    print(f"\nlive run 11, 11.5 Hz: {r['status']} {r['error'] or ''}; idle actuator "
          f"(f, its answer, the rest, as shares of the driven RMS): {shares}")
    assert r["status"] == "done", r["error"]
    assert measured_steps(r) == [11.0, 11.5]
    assert max(x["idle_answer_rel"] for x in idle) > 0.04   # measured 0.053 at 11 Hz
    assert all(x["idle_rest_rel"] < 0.01 for x in idle)     # measured 0.003


def test_the_live_idle_check_refuses_a_second_excitation():
    """check_idle on made-up forces: a loop's answer at the step's frequency of 8 % of the
    driven force passes; 20 N at 7 Hz on top of it (someone else's command) is refused,
    naming the actuator and the step."""
    from twin.ident.correlation import Window
    from twin.server.ident_analysis import check_idle

    fs, f, n = 1000.0, 11.0, 2000
    t = np.arange(n) / fs
    rng = np.random.default_rng(1)
    f1 = 200 * np.sin(2 * np.pi * f * t) + 0.5 * rng.standard_normal(n)
    answer = 16 * np.sin(2 * np.pi * f * t + 1.0) + 0.5 * rng.standard_normal(n)
    w = [Window(1, f, 0, 22, n, 200.0)]
    ok = check_idle(w, (f1, answer), fs, 0.05, "car x/y")
    assert ok[0]["idle_answer_rel"] == pytest.approx(0.08, rel=0.02)
    assert ok[0]["idle_rest_rel"] < 0.01
    foreign = answer + 20 * np.sin(2 * np.pi * 7.0 * t)
    with pytest.raises(InputError, match=r"^car x/y: actuator 2, commanded zero during the "
                                         r"11 Hz step of actuator 1, measured 14.\d N RMS "
                                         r"besides its loop's answer"):
        check_idle(w, (f1, foreign), fs, 0.05, "car x/y")
