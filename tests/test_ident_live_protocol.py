"""The live identification run's protocol (twin.ident.live_run) against an in-process
tower: the emulator's plant and command channels (twin.tower, the standstill scenario)
stepped block by block, on a simulated wall clock, without a bus or a thread.

Everything here is deterministic: the plant's noise is seeded and the wall clock is the
sensor clock over the tower's speed, so a stall or a refusal happens at the same sample
every time. The bus adapter and the server's manager are tested against the real
emulator process in test_ident_runs.py.
"""

from __future__ import annotations

import numpy as np
import pytest

from twin import params as params_mod
from twin.ident.config import load_config
from twin.ident.live_run import AbortWait, LiveRun, RunFailed, check_standstill
from twin.ident.sample_store import SampleStore
from twin.ident.timeline import Timeline, live_plan
from twin.server.ident_request import run_settings
from twin.tower.emulator import Emulator, block_streams
from twin.tower.scenario import load_scenario, scenario_path

CAR = "rottweil/car1"
ABORT_KEY = "multi/rottweil/car1/abort"


class InProcessTower:
    """The emulator's plant and command channels, played one sensor block at a time; its
    blocks go into a :class:`SampleStore` as the bus adapter would put them."""

    def __init__(self, speed: float = 1.0):
        self.params = params_mod.load()
        self.em = Emulator(load_scenario(scenario_path("standstill")), params=self.params)
        self.store = SampleStore()
        self.speed = speed
        self.block_s = self.em.batch * self.em.plant.dt_s
        self.now_s = 0.0

    def step(self, deliver: bool = True) -> None:
        """One block of the tower's clock; ``deliver=False``: the samples never arrive."""
        block = self.em.step_block()
        self.now_s += self.block_s / self.speed
        if not deliver:
            return
        streams = block_streams(block)
        for name, key, cols in (("f1", "actuator1", [0]), ("f2", "actuator2", [0]),
                                ("cabin", "cabin", [0, 1, 2]),
                                ("sledge", "sledge", [0, 1, 2, 3, 4, 5])):
            self.store.add(name, block.t0_ns, block.dt_ns, streams[key][:, cols], self.now_s)
        self.store.note_travel(block.travel[:, 1])

    def offer(self, commands, actuators) -> None:
        for cmd in commands:
            for a in actuators:
                self.em.commands[a - 1].offer(cmd.setpoints[:, a - 1], self.em._speed)


def start_run(tower: InProcessTower, freqs, actuators=(1,), amplitude_N=200.0, **over):
    settings = run_settings(over)
    for _ in range(5):  # the first blocks, as the run waits for them
        tower.step()
    plan = live_plan(freqs, amplitude_N, tower.params, load_config())
    tl = Timeline(plan, actuators, tower.store.fs)
    return LiveRun(tl, tower.store, settings, CAR, ABORT_KEY, actuators, amplitude_N,
                   tower.now_s)


def drive(tower: InProcessTower, live: LiveRun, stalls=(), max_s: float = 200.0):
    """Advance the run once per block until it is done (or raises). ``stalls``: (from,
    to) wall times in which the run's process does not run (the tower plays on, the
    samples wait in the store). Returns the ticks and every setpoint sent, (n, 2)."""
    ticks, sent = [], []
    while tower.now_s < max_s:
        tower.step()
        if any(a <= tower.now_s < b for a, b in stalls):
            continue
        tick = live.advance(tower.store.newest(), tower.now_s)
        tower.offer(tick.commands, live.actuators)
        ticks.append(tick)
        sent.extend(c.setpoints for c in tick.commands)
        if tick.done:
            return ticks, np.concatenate(sent)
    raise AssertionError(f"the run did not end within {max_s} s")


def notes_of(ticks) -> dict:
    out = {}
    for t in ticks:
        out.update(t.notes)
    return out


def test_a_quiet_run_plays_every_step_where_the_tower_played_it():
    """Two steps on actuator 1: done with no underrun or replay, a window per step, and
    in every window the measured force is the commanded sine at the place the run found
    (within 2 % RMS of the amplitude: the drive's tracking and the sensor noise)."""
    tower = InProcessTower()
    live = start_run(tower, [5.5, 9.5])
    ticks, sent = drive(tower, live)
    notes = notes_of(ticks)
    assert ticks[-1].progress == {"step": 2, "of": 2, "f_hz": 9.5, "actuator": 1,
                                  "replays": 0}
    assert notes["underruns"] == 0 and notes["replays"] == 0
    assert np.array_equal(sent, live.tl.cmd)  # every setpoint once, in order
    m = live.measured()
    assert [w.f_hz for w in m.windows] == [5.5, 9.5]
    for w, e in zip(m.windows, live.tl.entries, strict=True):
        commanded = live.tl.cmd[w.start + m.i0 - e.k0:w.stop + m.i0 - e.k0, 0]
        measured = m.f1[w.start:w.stop]
        err = np.sqrt(np.mean((measured - commanded) ** 2)) / 200.0
        assert err < 0.02, f"{w.f_hz} Hz: measured force off the commanded by {err:.3f}"
        # the drive's current loop gives up a little amplitude (2.2 % at 9.5 Hz)
        assert w.amplitude_N == pytest.approx(200.0, rel=0.05)
    assert m.Y.shape == (len(m.f1), 3) and m.S.shape == (len(m.f1), 6)
    assert np.isfinite(m.Y).all() and m.notes["gaps_samples"] == 0


def test_the_protocol_is_deterministic():
    """The same tower and request twice: the same commands, windows and notes."""
    runs = []
    for _ in range(2):
        tower = InProcessTower()
        live = start_run(tower, [6.0])
        ticks, sent = drive(tower, live)
        runs.append((sent, [(w.start, w.stop) for w in live.measured().windows],
                     notes_of(ticks)))
    assert np.array_equal(runs[0][0], runs[1][0])
    assert runs[0][1:] == runs[1][1:]


def test_a_stall_drains_the_queue_once_and_the_lead_then_covers_it():
    """The run's process stalls 1.2 s (wall) twice with 0.5 s of wall time ahead: the
    first stall lets the tower's queue run dry (one underrun, that step disturbed and
    played again); the lead then grows past the stall, so the second one passes."""
    tower = InProcessTower()
    live = start_run(tower, [5.5, 9.5], min_lead_wall_s=0.5)
    t0 = tower.now_s
    ticks, _ = drive(tower, live, stalls=[(t0 + 6.0, t0 + 7.2), (t0 + 20.0, t0 + 21.2)])
    notes = notes_of(ticks)
    s = live.settings
    assert notes["underruns"] == 1 and notes["replays"] == 1, notes
    assert notes["disturbed"][0]["why"] == "the command stream ran dry"
    assert notes["max_data_gap_wall_s"] == pytest.approx(1.2, abs=0.02)
    assert notes["lead_samples"] >= int(s["lead_gap_factor"] * 1.2 * live.fs) - 1
    assert any("played again" in w for t in ticks for w in t.warnings)
    assert sorted(w.f_hz for w in live.measured().windows) == [5.5, 9.5]


def test_commands_the_tower_refuses_fail_the_run_with_the_reason():
    """900 N against the tower's 800 N limit: the tower refuses every batch above it and
    plays the rest, so the measured hold is no steady sine: the step is played again,
    disturbed again, and the run fails naming the limits."""
    tower = InProcessTower()
    live = start_run(tower, [5.0], amplitude_N=900.0)
    with pytest.raises(RunFailed, match="force or frequency limit"):
        drive(tower, live)
    assert tower.em.drops.as_dict()  # the refusals, counted by the tower


def test_an_abort_by_someone_else_fails_the_run_at_once():
    tower = InProcessTower()
    live = start_run(tower, [5.0, 6.0])
    t0 = tower.now_s
    with pytest.raises(RunFailed, match=f"does not follow.*aborted on {ABORT_KEY}"):
        while True:
            tower.step()
            if tower.now_s > t0 + 5.0 and not tower.store.abort_seen:
                tower.store.abort_seen = True
                for ch in tower.em.commands:
                    ch.abort()
            tick = live.advance(tower.store.newest(), tower.now_s)
            tower.offer(tick.commands, live.actuators)
            assert tick.progress["step"] == 1 and tower.now_s < t0 + 10.0


def test_sensor_data_that_stop_fail_the_run():
    tower = InProcessTower()
    live = start_run(tower, [5.0])
    live.advance(tower.store.newest(), tower.now_s)
    stop = live.settings["stall_timeout_s"]
    with pytest.raises(RunFailed, match="sensor data stopped"):
        while tower.now_s < 100:
            tower.step(deliver=False)
            live.advance(tower.store.newest(), tower.now_s)
    assert tower.now_s == pytest.approx(live.last_new_s + stop, abs=2 * tower.block_s)


def test_a_car_that_starts_to_travel_fails_the_run():
    tower = InProcessTower()
    live = start_run(tower, [5.0])
    live.advance(tower.store.newest(), tower.now_s)
    tower.store.speed_m_s = 0.5
    with pytest.raises(RunFailed, match="started to travel"):
        live.advance(tower.store.newest(), tower.now_s)
    with pytest.raises(RunFailed, match="travels"):
        check_standstill(-0.5, 0.01, CAR, "travels")
    check_standstill(0.005, 0.01, CAR, "travels")  # at standstill: no error


def test_the_deadline_fails_a_run_the_tower_plays_too_slowly():
    """The tower at a tenth of real time: the run's wall-clock deadline passes."""
    tower = InProcessTower(speed=0.1)
    live = start_run(tower, [5.0])
    with pytest.raises(RunFailed, match="passed its deadline"):
        drive(tower, live, max_s=1e4)
    assert tower.now_s > live.deadline_s


def test_after_an_abort_the_reset_waits_the_ramp_and_quiet_forces():
    """Abort mid-step: the tower ramps down; AbortWait says reset once abort_ramp_s +
    abort_margin_s of sensor time have passed and the forces are below abort_quiet_N."""
    tower = InProcessTower()
    live = start_run(tower, [5.0])
    t0 = tower.now_s
    while tower.now_s < t0 + 5.0:
        tower.step()
        tower.offer(live.advance(tower.store.newest(), tower.now_s).commands, (1,))
    for ch in tower.em.commands:
        ch.abort()
    s = live.settings
    start = tower.store.newest()
    wait = AbortWait(tower.store, s, (1,), start, tower.now_s)
    assert not wait.ready(start, tower.now_s)
    loud = max(wait.forces().values())
    while not wait.ready(tower.store.newest(), tower.now_s):
        tower.step()
    waited = wait.notes()["abort"]
    assert loud > 50
    assert waited["waited_s"] >= s["abort_ramp_s"] + s["abort_margin_s"] - 1e-9
    assert all(v < s["abort_quiet_N"] for v in waited["force_at_reset_N"].values())
