"""Physical admissibility of a parameter set (twin.params_admissible, bounds in
config/params_bounds.toml) at every entry point: the file (twin.params.load), the command
line (`--params FILE`: exit 2, one line naming file, key and bound), the server's store
(`PUT /api/params` and an adopted identification result both go through
ParamsStore.update) and a real `twin serve` (422 naming key and bound; the set in force,
the versions and the live twin unchanged). The project's own set passes, and so does a
plausible change (frame mass +5 %).
"""

from __future__ import annotations

import json
import re
import subprocess
import sys

import pytest
from path_helpers import ENV, ROOT
from server_helpers import ServedTwin

from twin import params as params_mod
from twin.errors import InputError
from twin.params import default_params_path, load_bounds
from twin.procs import wait_for

TEXT = default_params_path().read_text()
BOUNDS_TEXT = (ROOT / "config" / "params_bounds.toml").read_text()
BOUNDS = load_bounds()
MASS, C_KEY, D_KEY = "bodies.frame_cabin.mass_kg", "bearing.c_Nm_per_rad", "bearing.d_Nms_per_rad"
C_TABLE1 = [8.446e5, 3.100e6, 7.319e5]
CAR = "rottweil/car1"


def bound(key: str, limit: str) -> str:
    """How a message states a per-key bound, from the bounds file (never retyped)."""
    return f"{limit} = {BOUNDS.per_key[key][1][limit]:g}"


def section_bound(section: str, name: str) -> str:
    return f"{name} = {BOUNDS.section[section][name]:g}"


SIDES = section_bound("actuators", "min_lateral_distance_m")

# The five hostile sets of issue 14: (flat values, TOML edit (pattern, replacement), the
# words the refusal must contain: the key and the bound).
HOSTILE = {
    "mass 1e308": ({MASS: 1e308}, (r"^mass_kg = 345.0", "mass_kg = 1e308"),
                   [MASS, bound(MASS, "max")]),
    "mass 1e-300": ({MASS: 1e-300}, (r"^mass_kg = 345.0", "mass_kg = 1e-300"),
                    [MASS, bound(MASS, "min")]),
    "stiffness 1e308": ({C_KEY: [1e308, *C_TABLE1[1:]]},
                        (r"^c_Nm_per_rad = \[8.446e5", "c_Nm_per_rad = [1e308"),
                        [C_KEY + "'[0]", bound(C_KEY, "max")]),
    "g 1e6": ({"gravity.g_m_per_s2": 1e6}, (r"^g_m_per_s2 = 9.81", "g_m_per_s2 = 1e6"),
              ["gravity.g_m_per_s2", bound("gravity.g_m_per_s2", "max")]),
    "actuators on one side": ({"signs.actuator_side_y": [1, 1]},
                              (r"^actuator_side_y = \[-1, 1\]", "actuator_side_y = [1, 1]"),
                              ["signs.actuator_side_y", "same side", SIDES]),
}

# Sets within every per-key bound refused by the later checks (sides, current loop, the
# model): (TOML edit, words).
REFUSED_WITHIN_BOUNDS = {
    "no equilibrium found (a soft bearing)": (
        (r"^c_Nm_per_rad = \[.*\]", "c_Nm_per_rad = [5e3, 5e3, 5e3]"),
        [C_KEY, "no static equilibrium found"]),
    "tilted equilibrium": ((r"^c_Nm_per_rad = \[.*\]", "c_Nm_per_rad = [2e4, 1.5e4, 2e4]"),
                           [C_KEY + "'[1]", "beta_b",
                            section_bound("equilibrium", "max_static_tilt_rad")]),
    "mode above the band": ((r"^c_Nm_per_rad = \[.*\]", "c_Nm_per_rad = [8e5, 1e9, 7e5]"),
                            [C_KEY + "'[1]", "beta_b", section_bound("modes", "f_max_hz")]),
    "no damping": ((r"^d_Nms_per_rad = \[.*\]", "d_Nms_per_rad = [0.0, 0.0, 0.0]"),
                   [D_KEY, "damping ratio", section_bound("modes", "zeta_min")]),
    "overdamped": ((r"^d_Nms_per_rad = \[.*\]", "d_Nms_per_rad = [1e6, 1e6, 1e6]"),
                   [D_KEY, "oscillate"]),
    "actuator at the bearing": ((r"^Bs_to_Be_m = \[0.611, 0.538", "Bs_to_Be_m = [0.611, 0.05"),
                                ["geometry.Bs_to_Be_m'[1]", SIDES]),
    "an actuator across the bearing's plane": (
        (r"^Se_to_Cel_m = \[0.504, 0.039", "Se_to_Cel_m = [0.504, 0.9"),
        ["geometry.Se_to_Cel_m'[1]", "other side", SIDES]),
    "current loop too fast for its rate": ((r"^bandwidth_hz = 300.0", "bandwidth_hz = 5000.0"),
                                           ["current_control.bandwidth_hz", "rate / 4"]),
}


def edited(edit: tuple[str, str], text: str = TEXT) -> str:
    new, n = re.subn(edit[0], edit[1], text, count=1, flags=re.M)
    assert n == 1, edit
    return new


def write(tmp_path, text: str, name: str = "set.toml"):
    path = tmp_path / name
    path.write_text(text)
    return path


def load_refusal(path) -> str:
    with pytest.raises(InputError) as exc:
        params_mod.load(path)
    msg = str(exc.value)
    assert str(path) in msg and "\n" not in msg, msg
    return msg


# ---- the library: twin.params.load ---------------------------------------------------------
@pytest.mark.parametrize("case", list(HOSTILE))
def test_load_refuses_a_hostile_set_naming_key_and_bound(case, tmp_path):
    _, edit, words = HOSTILE[case]
    msg = load_refusal(write(tmp_path, edited(edit)))
    for w in words:
        assert w in msg, (case, msg)


@pytest.mark.integration
def test_a_silly_magnitude_is_refused_before_any_model_is_built(tmp_path):
    """The per-key bounds come first: a process that loads a hostile set never imports
    the model (nor numba, whose first compilation takes about 20 s)."""
    path = write(tmp_path, edited(HOSTILE["mass 1e308"][1]))
    code = ("import sys\nfrom twin import params\nfrom twin.errors import InputError\n"
            f"try:\n    params.load({str(path)!r})\nexcept InputError as exc:\n"
            "    print(exc)\n"
            "print(sorted(m for m in ('twin.model.car', 'numba') if m in sys.modules))")
    r = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=ENV, capture_output=True,
                       text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    refusal, imported = r.stdout.strip().splitlines()
    assert MASS in refusal and bound(MASS, "max") in refusal
    assert imported == "[]", imported


@pytest.mark.parametrize("case", list(REFUSED_WITHIN_BOUNDS))
def test_load_refuses_a_set_the_twin_cannot_use(case, tmp_path):
    edit, words = REFUSED_WITHIN_BOUNDS[case]
    msg = load_refusal(write(tmp_path, edited(edit)))
    for w in words:
        assert w in msg, (case, msg)


def test_the_projects_set_and_a_small_change_pass(tmp_path):
    """config/multi_rottweil.toml is admissible, its modes inside the band; frame mass
    +5 % is too (the refusals above come from the edits)."""
    verdict = params_mod.check_admissible(params_mod.load())
    band = BOUNDS.section["modes"]
    assert len(verdict.modes) == 3
    assert all(band["f_min_hz"] <= m["f_hz"] <= band["f_max_hz"] for m in verdict.modes)
    assert all(m["zeta"] >= band["zeta_min"] for m in verdict.modes)
    heavier = params_mod.load(write(tmp_path, edited(
        (r"^mass_kg = 345.0", f"mass_kg = {345.0 * 1.05!r}"))))
    assert heavier[MASS] == pytest.approx(362.25)


def test_every_numeric_key_has_exactly_one_bound(tmp_path):
    """The bounds file covers every number of the schema; a key left out, a pattern that
    matches nothing, or min above max is an error of the file, naming it."""
    numeric = [k for k, s in params_mod.SCHEMA.items()
               if s.kind in ("float", "vec3", "points") or (s.kind == "int" and s.positive)]
    assert sorted(BOUNDS.per_key) == sorted(numeric)
    cases = {
        "a key left out": ((r'^"gravity.g_m_per_s2" = .*$', ""), "gravity.g_m_per_s2"),
        "a pattern matching nothing": ((r'^"geometry.\*"', '"geometri.*"'), "matches no"),
        "min above max": ((r"min = 9.7, max = 9.9", "min = 9.9, max = 9.7"), "min <= max"),
    }
    for case, (edit, word) in cases.items():
        path = write(tmp_path, edited(edit, BOUNDS_TEXT), "bounds.toml")
        with pytest.raises(InputError, match=re.escape(word)) as exc:
            load_bounds(path)
        assert "bounds.toml" in str(exc.value), case


# ---- the command line: --params FILE -------------------------------------------------------
@pytest.mark.integration
def test_cli_refuses_with_exit_2_naming_file_key_and_bound(tmp_path):
    """`twin params show --params FILE` (every `--params` reads through twin.params.load):
    exit code 2 and one line on stderr naming the file, the key and the bound."""
    for case, (_, edit, words) in HOSTILE.items():
        path = write(tmp_path, edited(edit), f"{case.replace(' ', '_')}.toml")
        r = subprocess.run([sys.executable, "-m", "twin.cli", "params", "show", "--params",
                            str(path)], cwd=ROOT, env=ENV, capture_output=True, text=True,
                           timeout=120)
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2, (case, r.stderr)
        assert len(lines) == 1 and lines[0].startswith("twin: error: "), (case, r.stderr)
        for w in [str(path), *words]:
            assert w in lines[0], (case, lines[0])
        assert r.stdout == ""
    r = subprocess.run([sys.executable, "-m", "twin.cli", "params", "show", "--params",
                        str(default_params_path()), "--json"], cwd=ROOT, env=ENV,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr


# ---- the store: PUT /api/params and an adopted fit ------------------------------------------
def test_store_refuses_and_keeps_the_set_in_force(tmp_path):
    """ParamsStore.update (PUT /api/params, twin.server.ident_adopt.adopt): a refused set
    writes no version file and leaves the set in force."""
    from twin.server.params_store import ParamsStore

    store = ParamsStore(tmp_path / "params", params_mod.load())
    files = sorted(p.name for p in (tmp_path / "params").iterdir())
    before, active = store.params.values, store.active
    for case, (values, _, words) in HOSTILE.items():
        with pytest.raises(InputError) as exc:
            store.update(values, case)
        for w in words:
            assert w in str(exc.value), (case, str(exc.value))
    assert store.params.values == before and store.active == active
    assert sorted(p.name for p in (tmp_path / "params").iterdir()) == files


def test_store_refuses_to_activate_a_stored_version_that_is_not_admissible(tmp_path):
    """A version stored before today's checks (written straight to its file here) is
    listed, but putting it in force is refused and the set in force stays."""
    from twin.server.params_store import ParamsStore

    store = ParamsStore(tmp_path / "params", params_mod.load())
    good = store.active
    values, _, words = HOSTILE[next(iter(HOSTILE))]
    updates = {k.replace(".", "__"): v for k, v in values.items()}
    tree = params_mod.load().replace(**updates).to_tree()
    doc = {"version": 7, "created_utc": "2026-01-01T00:00:00Z", "note": "old",
           "changed": list(values), "tree": tree}
    (tmp_path / "params" / "v0007.json").write_text(json.dumps(doc))
    store = ParamsStore(tmp_path / "params", params_mod.load())
    assert 7 in store.versions and store.active == good
    with pytest.raises(InputError) as exc:
        store.activate(7)
    for w in words:
        assert w in str(exc.value), str(exc.value)
    assert store.active == good


# ---- a real twin serve ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def served(tmp_path_factory):
    data = tmp_path_factory.mktemp("admissible")
    with ServedTwin(data, scenario="standstill", speed=2.0, viser=False) as s:
        s.wait_for_car(CAR, samples=1000)
        yield s


def car_samples(served) -> int:
    entry = next(e for e in served.client.get("/api/cars").json() if e["car"] == CAR)
    return entry["samples_buffered"]


def assert_twin_running(served, timeout_s: float = 30.0) -> None:
    """The live twin still produces samples: its buffer grows."""
    start = car_samples(served)
    try:
        wait_for(lambda: car_samples(served) > start, timeout_s, f"a new sample of {CAR}",
                 poll_s=0.5)
    except RuntimeError as exc:
        raise AssertionError(f"{exc}:\n{served.log_tail()}") from None


@pytest.mark.integration
@pytest.mark.parametrize("case", list(HOSTILE))
def test_put_refuses_with_422_and_changes_nothing(served, case):
    values, _, words = HOSTILE[case]
    before = served.anonymous.get("/api/params").json()
    versions = served.anonymous.get("/api/params/versions").json()
    r = served.client.put("/api/params", json={"values": values, "note": case})
    assert r.status_code == 422, (case, r.status_code, r.text)
    detail = r.json()["detail"]
    for w in words:
        assert w in detail, (case, detail)
    assert served.anonymous.get("/api/params").json() == before
    assert served.anonymous.get("/api/params/versions").json() == versions
    assert_twin_running(served)


@pytest.mark.integration
def test_put_accepts_a_plausible_change(served):
    """Frame mass +5 %: a new version in force, and the twin runs on it."""
    n_before = len(served.anonymous.get("/api/params/versions").json())
    mass = params_mod.load()[MASS] * 1.05
    r = served.client.put("/api/params", json={"values": {MASS: mass}, "note": "+5 %"})
    assert r.status_code == 201, r.text
    assert len(served.anonymous.get("/api/params/versions").json()) == n_before + 1
    by_key = {v["key"]: v["value"] for v in served.anonymous.get("/api/params").json()["values"]}
    assert by_key[MASS] == pytest.approx(mass)
    assert_twin_running(served)
