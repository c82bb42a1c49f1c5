"""The MuJoCo plant (twin.tower.mujoco_plant) against the twin: the same car, built
independently in MuJoCo from the parameter file, must have the twin's static
equilibrium, modes and frequency responses (sledge held: the 3-DOF twin; free: the
native 9-DOF plant), and every effect switch must change what the tower reports.
Printed with ``pytest -s``."""

import subprocess
import sys

import numpy as np
import pytest

pytest.importorskip("mujoco")

from twin.errors import InputError  # noqa: E402
from twin.model.linear import linearize  # noqa: E402
from twin.tower.mujoco_linear import linearize as mj_linearize  # noqa: E402
from twin.tower.mujoco_plant import MujocoPlant  # noqa: E402
from twin.tower.plant import TowerPlant, make_plant  # noqa: E402
from twin.tower.scenario import load_scenario  # noqa: E402

F_HZ = np.arange(1.0, 30.01, 0.5)
NAMES = ("alpha_b", "beta_b", "gamma_b")


@pytest.fixture(scope="module")
def demo():
    return load_scenario("demo")


@pytest.fixture(scope="module")
def held(demo, params):
    return MujocoPlant(demo, params, sledge="held")


@pytest.fixture(scope="module")
def held_linear(held):
    return mj_linearize(held)


@pytest.fixture(scope="module")
def twin_linear(twin_model):
    return linearize(twin_model)


def test_held_equilibrium_is_the_twins(held, twin_model):
    mj = held.bearing_angles()
    tw = twin_model.equilibrium()[:3]
    print(f"\nequilibrium MuJoCo {mj} twin {tw} rad, |qacc| left {held.equilibrium_residual:.1e}")
    assert 7e-4 < tw[1] < 9e-4  # gravity pitches the frame, beta_b ~0.8 mrad
    for name, a, b in zip(NAMES, mj, tw, strict=True):
        assert abs(a - b) <= max(5e-3 * abs(b), 1e-7), (
            f"equilibrium {name}: MuJoCo {a:.9e} rad, twin {b:.9e} rad, "
            f"differ by {a - b:.2e} rad")


def test_held_modes_are_the_twins(held_linear, twin_linear):
    mj = held_linear.modes()
    tw = [(m.f_hz, m.zeta) for m in twin_linear.modes()]
    print("\nmodes MuJoCo", [(round(f, 4), round(z, 4)) for f, z in mj])
    print("modes twin  ", [(round(f, 4), round(z, 4)) for f, z in tw])
    assert len(mj) == 3, f"MuJoCo plant has {len(mj)} modes below 200 Hz, the twin 3: {mj}"
    for k, ((f, z), (ft, zt)) in enumerate(zip(mj, tw, strict=True)):
        assert abs(f / ft - 1) < 5e-3, (f"mode {k + 1} frequency: MuJoCo {f:.4f} Hz, twin "
                                        f"{ft:.4f} Hz, differ by {100 * (f / ft - 1):+.3f} %")
        assert abs(z / zt - 1) < 2e-2, (f"mode {k + 1} damping ratio: MuJoCo {z:.5f}, twin "
                                        f"{zt:.5f}, differ by {100 * (z / zt - 1):+.2f} %")


@pytest.mark.parametrize("inp", ["f1", "f2"])
def test_held_cabin_imu_response_is_the_twins(held_linear, twin_linear, inp):
    mj = held_linear.frf(F_HZ, int(inp[1]) - 1, "cabin_imu_f")
    tw = twin_linear.frf(F_HZ, inp, "cabin_imu")
    for axis in range(3):
        peak = np.abs(tw[:, axis]).max()
        err = np.abs(mj[:, axis] - tw[:, axis])
        k = int(np.argmax(err))
        print(f"\nFRF {inp} -> cabin IMU {'xyz'[axis]}: largest difference "
              f"{err[k] / peak:.2e} of the peak {peak:.3e} (m/s^2)/N at {F_HZ[k]} Hz")
        assert err[k] <= 0.02 * peak, (
            f"FRF {inp} -> cabin IMU {'xyz'[axis]} at {F_HZ[k]} Hz: MuJoCo {mj[k, axis]:.4e},"
            f" twin {tw[k, axis]:.4e} (m/s^2)/N, differ by {100 * err[k] / peak:.2f} % of "
            f"the peak")


def test_closing_condition_holds_under_a_sine(demo, params):
    """The stiff equality connect keeps S_ei on its rail point during a 400 N sine."""
    import mujoco
    pl = MujocoPlant(demo, params, sledge="held")
    t = (np.arange(300) + 1) * pl.dt_s
    f = np.column_stack([400 * np.sin(2 * np.pi * 11.5 * t), np.zeros_like(t)])
    worst, stroke = 0.0, 0.0
    for j in range(0, 300, 10):
        pl.advance(f[j:j + 10])
        for i in (1, 2):
            site = mujoco.mj_name2id(pl.model, mujoco.mjtObj.mjOBJ_SITE, f"S_e{i}")
            worst = max(worst, np.abs(pl.data.site_xpos[site] - params.points[f"Se{i}_O"]).max())
        stroke = max(stroke, np.abs(pl.data.qpos[pl.stroke_dofs]).max())
    print(f"\nclosing condition: |S_e - rail| <= {worst:.1e} m at strokes up to {stroke:.1e} m")
    assert worst < 1e-4 * stroke, (f"closing condition violated by {worst:.2e} m at a stroke "
                                   f"of {stroke:.2e} m")


def test_free_modes_and_equilibrium_are_the_native_plants(demo, params, free_model):
    pl = MujocoPlant(demo, params)
    mj = [f for f, _ in mj_linearize(pl).modes()]
    nat = [m.f_hz for m in linearize(free_model).modes()]
    print("\nfree modes MuJoCo", np.round(mj, 4), "\nfree modes native", np.round(nat, 4))
    assert len(mj) == len(nat) == 9, f"{len(mj)} MuJoCo modes, {len(nat)} native"
    assert abs(mj[0] - 4.71) < 0.01, f"lowest free mode {mj[0]:.4f} Hz (README: 4.71)"
    for k, (a, b) in enumerate(zip(mj, nat, strict=True)):
        assert abs(a / b - 1) < 5e-3, (f"free mode {k + 1}: MuJoCo {a:.4f} Hz, native "
                                       f"{b:.4f} Hz, differ by {100 * (a / b - 1):+.3f} %")
    q_nat = free_model.equilibrium()[:free_model.n]
    q_mj = pl.data.qpos[np.r_[pl.sledge_dofs, pl.bearing_dofs]]
    assert np.allclose(q_mj, q_nat, rtol=5e-3, atol=1e-9), (
        f"free equilibrium: MuJoCo {q_mj}, native {q_nat}")


def _sine(pl, n=500, amplitude=200.0, f_hz=9.5):
    t = (np.arange(n) + 1) * pl.dt_s
    f = np.column_stack([amplitude * np.sin(2 * np.pi * f_hz * t), np.zeros(n)])
    return pl.advance(f)


def test_time_response_is_the_native_plants(demo, params):
    """Through ``advance``: drives, rails, sensor timing and the force's sign."""
    scenario = demo.with_effects({})
    scenario.values["plant"]["model"] = "mujoco"
    plant = make_plant(scenario, params)
    assert isinstance(plant, MujocoPlant)
    nat, mj = _sine(TowerPlant(demo, params)), _sine(plant)
    for field in ("truth_cabin", "force_applied", "truth_sledge"):
        a, b = getattr(mj, field), getattr(nat, field)
        if field == "truth_cabin":  # the dynamic part: gravity's 9.81 on z is shared
            a, b = a - a[0], b - b[0]
        scale = np.abs(b).max(axis=0) + 1e-12
        err = (np.abs(a - b).max(axis=0) / scale).max()
        print(f"\n{field}: largest difference {err:.1e} of the native's peak")
        assert err < 0.02, f"{field}: MuJoCo and native differ by {100 * err:.2f} % of the peak"
    assert mj.cabin.shape == nat.cabin.shape and mj.t0_ns == nat.t0_ns


EFFECT_FILES = ("structural_mode", "actuator_lag", "friction", "stiffness_nonlinearity",
                "delay", "sensor_misalignment", "force_ripple")


@pytest.mark.parametrize("name", EFFECT_FILES)
def test_each_effect_changes_what_the_tower_reports(demo, params, name):
    eff = load_scenario(name).effects
    off = _sine(MujocoPlant(demo, params), 400)
    on = _sine(MujocoPlant(demo.with_effects(eff), params), 400)
    streams = {"cabin": (off.cabin, on.cabin), "actuator": (off.actuator, on.actuator),
               "force_applied": (off.force_applied, on.force_applied)}
    change = {k: float(np.abs(a - b).max()) for k, (a, b) in streams.items()}
    print(f"\n{name}: largest change {change}")
    threshold = {"cabin": 0.02, "actuator": 1.0, "force_applied": 1.0}
    assert any(change[k] > threshold[k] for k in change), f"{name} changes nothing: {change}"


def test_cubic_stiffness_callback_is_the_polynomial(demo, params):
    """Both ways of the cubic bearing spring agree, and the process-global passive
    callback leaves other models (and compiling them) alone."""
    sc = demo.with_effects(load_scenario("stiffness_nonlinearity").effects)
    poly = _sine(MujocoPlant(sc, params, cubic_callback=False), 300, 400.0, 5.5)
    cb_plant = MujocoPlant(sc, params, cubic_callback=True)
    cb = _sine(cb_plant, 300, 400.0, 5.5)
    plain = _sine(MujocoPlant(demo, params), 300, 400.0, 5.5)  # compiled with it installed
    err = np.abs(cb.truth_cabin - poly.truth_cabin).max()
    change = np.abs(plain.truth_cabin - poly.truth_cabin).max()
    print(f"\ncubic: callback vs polynomial {err:.1e} m/s^2, against linear {change:.2e}")
    assert err < 1e-6 * max(change, 1.0) + 1e-9 and change > 1e-2, (err, change)


def test_structural_mode_is_a_mass_on_a_spring(demo, params):
    """The modal body shows as a mode at its frequency; the rigid car's modes stay."""
    eff = load_scenario("structural_mode").effects
    pl = MujocoPlant(demo.with_effects(eff), params, sledge="held")
    modes = [f for f, _ in mj_linearize(pl).modes()]
    print("\nheld modes with the 23 Hz structural mode", np.round(modes, 3))
    assert len(modes) == 4 and abs(modes[-1] / 23.0 - 1) < 0.1, modes


def test_bad_plant_model_names_file_and_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(f'schema = "multi-twin.scenario.v1"\nbase = "{load_scenario().source}"\n'
                   '[plant]\nmodel = "bullet"\n')
    with pytest.raises(InputError, match=r"bad.toml: key 'plant.model'"):
        load_scenario(bad)


@pytest.mark.integration
def test_emulate_cli_writes_a_mujoco_scenario(tmp_path):
    out = tmp_path / "mj.csv"
    run = subprocess.run([sys.executable, "-m", "twin.cli", "emulate", "--plant", "mujoco",
                          "--to-file", str(out), "--duration", "2"],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    data = np.genfromtxt(out, delimiter=",", names=True)
    assert len(data) == 2000
    rest = data["t"] < 0.9  # the first ride starts at 1 s
    assert abs(np.median(data["cabin_az"][rest]) - 9.81) < 0.05
