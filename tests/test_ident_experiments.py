"""Identification on recordings of a plant that is not the twin's own (issue 12).

The recordings are made by the tower emulator (``twin emulate --to-file``) on
``config/scenarios/ident_experiments.toml``: its plant has the sledge free on its guide
rollers (it moves under the actuators' reaction forces), PI drives (the idle one answers
its neighbour's stroke through the back-EMF), sensor noise, bias and quantization; the
stepped sine of actuator 1 runs at 400 N and again at 150 N, then actuator 2's at 400 N,
in steps of 5 s. The fit starts 15 to 25 % off the truth (Table 1, the plant's set).
With ``[plant] model = "mujoco"`` the same recording comes from a MuJoCo model of the
car that shares no code with the twin: the real proof.
"""

import json
import re

import numpy as np
import pytest

from twin import params as params_mod
from twin.cli import main
from twin.errors import InputError
from twin.ident.config import load_config
from twin.ident.correlation import estimate
from twin.ident.fit import C_KEY, D_KEY, PARAM_NAMES, fit
from twin.ident.records import read
from twin.ident.steps import Window, assign_experiments, find_windows
from twin.tomlconfig import read_toml

SCENARIO = params_mod.config_dir() / "scenarios" / "ident_experiments.toml"
START = [1.2, 0.85, 1.15, 0.8, 1.25, 1.2]   # start / truth for c_alpha .. d_gamma


def _mujoco_missing() -> str | None:
    try:
        import mujoco  # noqa: F401

        from twin.tower import mujoco_plant  # noqa: F401
        from twin.tower.scenario import SCHEMA
    except ImportError as exc:
        return f"the MuJoCo plant is not there yet ({exc})"
    if "model" not in SCHEMA["plant"]:
        return "the scenario has no [plant] model key yet"
    return None


def _toml(v) -> str:
    if isinstance(v, float) and np.isinf(v):
        return "inf"
    return json.dumps(v)


def _record(tmp_path, plant: str = "native", freqs=None) -> str:
    """``twin emulate --to-file`` on the scenario, with ``plant`` and ``freqs``.

    The scenario's own sections are written out again over its base (a scenario's base
    is found next to the file that names it first, not next to its own file)."""
    from twin.tower.scenario import load_scenario
    scen = load_scenario(SCENARIO)
    exc = dict(scen["excitation"])
    if freqs is not None:
        exc["frequencies_hz"] = list(freqs)
    base = read_toml(SCENARIO)["base"]
    text = [f'schema = "multi-twin.scenario.v1"\nbase = "{SCENARIO.parent / base}"\n'
            f"seed = {scen.seed}\n"]
    if plant != "native":
        text.append(f'[plant]\nmodel = "{plant}"\n')
    for section, values in (("ride", scen["ride"]), ("excitation", exc)):
        text.append(f"[{section}]\n" + "".join(f"{k} = {_toml(v)}\n"
                                               for k, v in values.items()))
    path = tmp_path / f"scenario_{plant}.toml"
    path.write_text("\n".join(text))
    duration = (exc["start_s"] + exc["step_s"] * len(exc["frequencies_hz"])
                * len(exc["program"]) + 0.5)
    out = tmp_path / f"rec_{plant}.csv"
    assert main(["emulate", "--scenario", str(path), "--to-file", str(out),
                 "--duration", f"{duration:.2f}"]) == 0
    return str(out)


def _quiet(fn, *a, **k):
    return fn(*a, **k)


@pytest.fixture(scope="module")
def cfg():
    return load_config()


@pytest.fixture(scope="module")
def truth():
    return _quiet(params_mod.load)


@pytest.fixture(scope="module")
def start(truth):
    v = np.array(list(truth[C_KEY]) + list(truth[D_KEY])) * START
    return _quiet(truth.replace, **{C_KEY: v[:3].tolist(), D_KEY: v[3:].tolist()})


@pytest.fixture(scope="module")
def native_csv(tmp_path_factory):
    return _record(tmp_path_factory.mktemp("ident_native"))


def _named(notes, actuator: int) -> set[float]:
    """Frequencies the notes name for an actuator ("actuator 1: step(s) at 1, 1.5 Hz")."""
    out = set()
    for n in notes:
        if n.startswith(f"actuator {actuator}:"):
            for m in re.finditer(r" at ([0-9., ]+) Hz", n):
                out |= {round(float(x), 2) for x in m.group(1).split(",") if x.strip()}
    return out


def _errors(result, truth):
    true = np.array(list(truth[C_KEY]) + list(truth[D_KEY]))
    got = np.array([result.params[k] for k in PARAM_NAMES])
    return got / true - 1


def _identify(path, start, cfg, sledge=True):
    from twin.ident.settle import target_settle_s
    data = read(path)
    notes: list[str] = []
    responses = estimate(data.f1, data.f2, data.Y, data.fs_hz, cfg["detect"], data.source,
                         sledge=data.sledge if sledge else None, notes=notes,
                         settle_target_s=target_settle_s(start, cfg["plan"]))
    return responses, _quiet(fit, responses, start, cfg["fit"]), notes


@pytest.mark.slow
@pytest.mark.parametrize("plant", ["native", "mujoco"])
def test_two_amplitudes_and_two_actuators_with_a_moving_sledge(plant, request, tmp_path,
                                                               truth, start, cfg):
    """(a) Three experiments, never merged; c within 0.5 %, d within 2 %; linear."""
    if plant == "native":
        path = request.getfixturevalue("native_csv")
    else:
        missing = _mujoco_missing()
        if missing:
            pytest.skip(missing)
        path = _record(tmp_path, "mujoco")
    responses, res, _ = _identify(path, start, cfg)
    assert [(r.experiment, r.actuator) for r in responses] == [(0, 1), (1, 1), (2, 2)]
    assert [round(r.amplitude_N, -1) for r in responses] == [400, 150, 400]
    for r in responses:  # every frequency once per experiment
        assert len(np.unique(np.round(r.f_hz, 3))) == len(r.f_hz)
    err = _errors(res, truth)
    print(f"\n{plant}: errors (%)", dict(zip(PARAM_NAMES, np.round(100 * err, 4),
                                          strict=True)),
          f"chi2/dof {res.cost / res.dof:.3g}")
    assert np.abs(err[:3]).max() < 0.005, err
    assert np.abs(err[3:]).max() < 0.02, err
    lin = res.to_dict()["linearity"]
    assert lin["linear"] is True and len(lin["pairs"]) == 1
    pair = lin["pairs"][0]
    assert pair["actuator"] == 1 and pair["experiments"] == [0, 1]
    assert len(pair["f_hz"]) == len(pair["gain_change"]) == len(pair["gain_change_se"]) \
        == len(pair["phase_rad"]) == len(pair["phase_se_rad"]) >= 5
    assert 0.01 < pair["p_value"] <= 1 and pair["dof"] == 2 * len(pair["f_hz"])
    assert not any("nonlinear" in w for w in res.warnings)


@pytest.mark.slow
def test_five_second_steps_every_step_used_or_named(native_csv, truth, cfg, capsys):
    """(b) 5 s steps fit with the defaults (``twin ident fit --json``): every step of the
    program is in a response or named in the warnings with its actuator."""
    from twin.tower.scenario import load_scenario
    assert main(["ident", "fit", native_csv, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    err = np.array([out["params"][k] for k in PARAM_NAMES]) / np.array(
        list(truth[C_KEY]) + list(truth[D_KEY])) - 1
    assert np.abs(err[:3]).max() < 0.005 and np.abs(err[3:]).max() < 0.02, err
    used = {(r["actuator"], round(f, 2)) for r in out["residuals"] for f in r["f_hz"]}
    exc = load_scenario(SCENARIO)["excitation"]
    for a in sorted({a for a, _ in exc["program"]}):
        named = _named(out["warnings"], a)
        for f in exc["frequencies_hz"]:
            assert (a, round(f, 2)) in used or round(f, 2) in named, (a, f, out["warnings"])
    # the short 1 Hz step cannot hold 3 periods after its guard: left out, named
    assert any(w.startswith("actuator 1:") and "left out: too short" in w
               for w in out["warnings"])
    # the 2 to 3 Hz steps are used, with the settle shortened and said so
    assert (1, 2.0) in used and (1, 3.0) in used
    assert any("settle time shortened" in w for w in out["warnings"])
    text = main(["ident", "frf", native_csv])
    captured = capsys.readouterr()
    assert text == 0 and "warning: actuator 1:" in captured.err


@pytest.mark.slow
def test_free_sledge_as_input_and_without_it(native_csv, truth, start, cfg):
    """(c) The sledge IMU makes the sledge's motion an input: recovered; without the
    sledge columns the fit holds the sledge at rest: biased, and warned."""
    _, with_s, _ = _identify(native_csv, start, cfg, sledge=True)
    _, without, notes = _identify(native_csv, start, cfg, sledge=False)
    e_with, e_without = _errors(with_s, truth), _errors(without, truth)
    print("\nwith the sledge (%)", np.round(100 * e_with, 3), "chi2/dof",
          f"{with_s.cost / with_s.dof:.3g}")
    print("sledge at rest (%)", np.round(100 * e_without, 3), "chi2/dof",
          f"{without.cost / without.dof:.3g}")
    assert np.abs(e_with[:3]).max() < 0.005 and np.abs(e_with[3:]).max() < 0.02
    assert np.abs(e_without).max() > 0.05          # biased ...
    assert without.cost / without.dof > 100 * with_s.cost / with_s.dof
    assert any("sledge is assumed at rest" in n for n in notes)   # ... and warned
    assert any("sledge is assumed at rest" in w for w in without.warnings)
    assert not any("sledge is assumed at rest" in w for w in with_s.warnings)


@pytest.mark.slow
def test_idle_actuator_answers_but_a_second_excitation_is_refused(native_csv, cfg):
    """(d) The idle drive's answer to its neighbour (back-EMF) is modelled, not refused;
    a force on the idle actuator at another frequency, or comparable at the same one, is
    refused."""
    data = read(native_csv)
    det = cfg["detect"]
    windows = find_windows(data.f1, data.f2, data.fs_hz, det, settle_target_s=3.0)
    # the old rule (idle RMS over the active one's above other_actuator_max_ratio)
    # would have refused this recording
    ratios = [np.std(data.f2[w.start:w.stop]) / np.std(data.f1[w.start:w.stop])
              for w in windows if w.actuator == 1]
    assert max(ratios) > det["other_actuator_max_ratio"], max(ratios)
    responses = estimate(data.f1, data.f2, data.Y, data.fs_hz, det, sledge=data.sledge,
                         settle_target_s=3.0)
    assert max(np.abs(r.idle).max() for r in responses) > det["other_actuator_max_ratio"]
    t = np.arange(len(data.f1)) / data.fs_hz
    on1 = np.zeros(len(t), bool)
    for w in windows:
        if w.actuator == 1:
            on1[w.start:w.stop] = True
    # a second excitation off the step frequencies: 20 N at 7.3 Hz on actuator 2
    other = data.f2 + 20.0 * np.sin(2 * np.pi * 7.3 * t) * on1
    with pytest.raises(InputError, match="both actuators active.*off the step's frequency"):
        estimate(data.f1, other, data.Y, data.fs_hz, det, windows=windows)
    # both driven at the step frequency: actuator 2 at half of actuator 1's force
    both = np.where(on1, data.f2 + 0.5 * data.f1, data.f2)
    with pytest.raises(InputError, match="both actuators active.*fundamental"):
        estimate(data.f1, both, data.Y, data.fs_hz, det, windows=windows)


def test_experiments_by_actuator_amplitude_pause_and_sweep(cfg):
    """A sweep that comes again (a frequency repeats, or the sweep turns), a new
    amplitude, a pause or another actuator starts a new experiment; a drive's drifting
    amplitude along one sweep does not."""
    det = cfg["detect"]
    fs = 1000.0

    def win(a, f, t0_s, amp):
        k = int(t0_s * fs)
        return Window(a, f, k, 10, k + 3000, amp, run_start=k - 3000, run_stop=k + 3100)

    steps = [(1, 2.0, 0, 400), (1, 4.0, 5, 430), (1, 6.0, 10, 470),      # drift: one
             (1, 2.0, 15, 400), (1, 4.0, 20, 400),                        # repeat
             (1, 6.0, 25, 150), (1, 8.0, 30, 150),                        # amplitude
             (1, 10.0, 35 + det["experiment_pause_s"] + 5, 150),          # pause
             (1, 9.0, 70, 150),                                           # turned
             (2, 12.0, 75, 150)]                                          # actuator
    ws = [win(*s) for s in steps]
    assign_experiments(ws, fs, det)
    assert [w.experiment for w in ws] == [0, 0, 0, 1, 1, 2, 2, 3, 4, 5]


def test_settle_auto_is_the_default_and_a_number_overrides(cfg, tmp_path):
    from twin.ident.config import validate_config
    from twin.tomlconfig import read_toml
    assert cfg["detect"]["settle_s"] == "auto"
    raw = read_toml(params_mod.config_dir() / "ident.toml")
    raw["detect"]["settle_s"] = 3
    assert validate_config(raw, "x")["detect"]["settle_s"] == 3.0
    raw["detect"]["settle_s"] = "soon"
    with pytest.raises(InputError, match="detect.settle_s"):
        validate_config(raw, "x")


def test_sledge_input_of_the_twin_is_the_free_model(truth):
    """The twin with the sledge's motion as input (eq. 5 with base excitation,
    :meth:`LinearModel.sledge_second_order`) gives the free-sledge model's cabin IMU
    response when fed that model's sledge motion, recovered from its sledge IMU through
    the twin's sensor model; with the sledge at rest it is off by 30 % and more."""
    from scipy import linalg

    from twin.ident.response_model import ResponseModel
    from twin.model import layout as L
    from twin.model.car import CarModel
    from twin.model.linear import linearize
    lf = linearize(CarModel(truth, "free"))
    m = ResponseModel(truth)
    f = np.array([2.0, 4.0, 8.0, 15.0, 20.0])
    nx = lf.A_ss.shape[0]
    y = np.array([lf.C_ss @ linalg.solve(2j * np.pi * fk * np.eye(nx) - lf.A_ss,
                                         lf.B_ss[:, 0]) + lf.D_ss[:, 0] for fk in f])
    cabin = y[:, L.Y_CABIN_F:L.Y_CABIN_F + 3]

    class R:  # a response of actuator 1 with only the sledge IMU as further input
        actuator, f_hz, idle = 1, f, None
        sledge_imu = y[:, L.Y_SLEDGE_F:L.Y_SLEDGE_F + 6]
    pred = m.predict(m.c0, m.d0, f, *m.drive(R))
    rest = m.frf(m.c0, m.d0, f)[:, :, 0]
    rel = np.abs(pred - cabin).max(axis=1) / np.abs(cabin).max(axis=1)
    assert rel.max() < 2e-3, rel           # the sag of the free sledge: ~3e-4
    assert (np.abs(rest - cabin).max(axis=1) / np.abs(cabin).max(axis=1)).min() > 0.3


def test_step_frequency_is_the_windows_not_the_settling_runs(cfg):
    """Each step's frequency comes from its measurement window: a drive answering the
    free decay that the ramp started (a 10.5 Hz beat at 2 % of the force, decaying in
    0.6 s) moves the crossings of the run's first seconds (11 ppm here), and a few ppm
    of frequency near a lightly damped mode are an error in G of 1 / (2 zeta) times as
    much. The bound is 4 times the noise-limited spread of the window's estimate."""
    det = {**cfg["detect"], "settle_s": 3.0}
    fs, f0, amp = 1000.0, 10.0, 400.0
    t = np.arange(int(6.0 * fs)) / fs
    ramp = np.clip(t / 0.2, 0.0, 1.0)
    beat = 0.02 * amp * np.exp(-t / 0.6) * np.sin(2 * np.pi * 10.5 * t + 0.3)
    f1 = ramp * amp * np.sin(2 * np.pi * f0 * t) + beat
    f1 = np.concatenate([np.zeros(500), f1, np.zeros(500)])
    rng = np.random.default_rng(5)
    f1 = f1 + 0.5 * rng.standard_normal(f1.size)
    ws = find_windows(f1, np.zeros_like(f1), fs, det, idle_check=False)
    assert len(ws) == 1
    err_ppm = 1e6 * (ws[0].f_hz / f0 - 1)
    print(f"\nstep frequency {ws[0].f_hz:.9f} Hz: {err_ppm:+.3f} ppm off")
    assert abs(err_ppm) < 2.0, f"step frequency {err_ppm:+.3f} ppm off the drive's {f0} Hz"
