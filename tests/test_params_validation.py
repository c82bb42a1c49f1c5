"""Loading a parameter set validates it; a wrong file gets an InputError naming the key
and the file (one line, no traceback), never a crash deep in the model."""

import re
import warnings

import pytest

from twin import params as params_mod
from twin.errors import InputError
from twin.params import default_params_path

TEXT = default_params_path().read_text()


def write(tmp_path, text, name="bad.toml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def sub(pattern, repl, count=1):
    new, n = re.subn(pattern, repl, TEXT, count=count, flags=re.M)
    assert n == count, pattern
    return new


def load_error(path):
    with pytest.raises(InputError) as exc:
        params_mod.load(path)
    msg = str(exc.value)
    assert str(path) in msg and "\n" not in msg
    return msg


CASES = {
    "unknown key with hint": (r"^mass_kg = 345.0", "mas_kg = 345.0",
                              ["bodies.frame_cabin.mas_kg", "did you mean",
                               "bodies.frame_cabin.mass_kg"]),
    "missing key": (r"^g_m_per_s2 = 9.81.*$", "", ["missing", "gravity.g_m_per_s2"]),
    "negative mass": (r"^mass_kg = 28.5", "mass_kg = -28.5",
                      ["bodies.actuator_active.mass_kg", "> 0"]),
    "non-positive-definite inertia": (r"\[137.07, 135.77, 131.98\]", "[137.07, 0.0, 131.98]",
                                      ["bodies.frame_cabin.inertia_kgm2", "positive definite"]),
    "not a rigid body": (r"\[170.83, 142.14, 31.30\]", "[170.83, 42.14, 31.30]",
                         ["bodies.sledge.inertia_kgm2", "triangle"]),
    "zero stiffness": (r"^k_N_per_m = 2.0e6", "k_N_per_m = 0.0", ["guide.k_N_per_m"]),
    "zero bearing stiffness": (r"\[8.446e5, 3.100e6, 7.319e5\]", "[8.446e5, 0, 7.319e5]",
                               ["bearing.c_Nm_per_rad"]),
    "wrong type": (r"^R_s_ohm = 3.8", 'R_s_ohm = "3.8"', ["pmlsm.R_s_ohm", "number"]),
    "wrong vector length": (r"^O_to_Bs_m = \[0.3, 0.0, 0.0\]", "O_to_Bs_m = [0.3, 0.0]",
                            ["geometry.O_to_Bs_m"]),
    "bad sign": (r"^Bs_to_Be_z = -1", "Bs_to_Be_z = 0", ["signs.Bs_to_Be_z"]),
    "inconsistent Bs_to_Cs": (r"^Bs_to_Cs_m = \[-0.11,", "Bs_to_Cs_m = [-0.12,",
                              ["geometry.Bs_to_Cs_m", "O_to_Cs_m - O_to_Bs_m"]),
    "bad TOML": (r"^mass_kg = 250.0", "mass_kg = 250.0 kg", ["not valid TOML"]),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_file_names_key_and_file(case, tmp_path):
    pattern, repl, words = CASES[case]
    msg = load_error(write(tmp_path, sub(pattern, repl)))
    for w in words:
        assert w in msg, (case, msg)


def test_missing_file(tmp_path):
    path = tmp_path / "nope.toml"
    msg = load_error(path)
    assert "cannot read" in msg


def test_default_file_loads_and_copy_is_equal(tmp_path):
    """Positive control: the unmodified text loads, so the failures above come from
    the edits."""
    a = params_mod.load(write(tmp_path, TEXT, "ok.toml"))
    b = params_mod.from_tree(a.to_tree())
    assert a.values == b.values


def test_triangle_rounding_is_a_note_on_the_set():
    """Table 1's I_eu breaks I_xx + I_yy >= I_zz by 0.001 kg m^2 (a rounding): a note on
    the set naming the key, not an error, and no warning from loading it (a notebook that
    loads the set is not told on every load; the command line tells the note once)."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        params = params_mod.load()
    assert len(params.notes) == 1, params.notes
    assert "actuator_passive.inertia_kgm2" in params.notes[0]
    assert "multi_rottweil.toml" in params.notes[0] and "0.001 kg m^2" in params.notes[0]
    fixed = params.replace(**{"bodies.actuator_passive.inertia_kgm2": [0.2, 0.2, 0.3]})
    assert fixed.notes == []


def test_replace_and_from_tree_validate(params):
    """Programmatic changes are validated as strictly as files."""
    with pytest.raises(InputError, match="bodies.sledge.mass_kg"):
        params.replace(**{"bodies.sledge.mass_kg": -1.0})
    with pytest.raises(InputError, match="unknown key"):
        params.replace(**{"bodies.sledge.mass": 1.0})
    tree = params.to_tree()
    tree["guide"]["k_N_per_m"] = -5.0
    with pytest.raises(InputError, match="guide.k_N_per_m"):
        params_mod.from_tree(tree, "<test>")
    # zero damping is allowed (the energy test needs it)
    params.replace(**{"bearing.d_Nms_per_rad": [0.0, 0.0, 0.0]})


def test_cli_params_show_bad_file(tmp_path, capsys):
    """`twin params show --params FILE` on a bad file: exit code 2, one line on stderr
    naming the key and the file."""
    pytest.importorskip("twin.commands.params")
    from twin import cli

    path = write(tmp_path, sub(r"^mass_kg = 28.5", "mass_kg = -28.5"))
    code = cli.main(["params", "show", "--params", str(path)])
    err = capsys.readouterr().err
    assert code == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "bodies.actuator_active.mass_kg" in lines[0]
    assert str(path) in lines[0] and "Traceback" not in err
