"""What the command line says: warnings formatted like errors (once, never Python's raw
``UserWarning``), and outputs into a folder that does not exist refused with exit code 2."""

import subprocess
import sys
import warnings

import pytest
from path_helpers import ENV, ROOT

from twin.cli import _warning_printer, main

EVA = ROOT / "tests" / "data" / "eva625" / "2024F1447R01.txt"


def twin_run(*args, timeout_s=300):
    return subprocess.run([sys.executable, "-m", "twin.cli", *map(str, args)], cwd=ROOT,
                          env=ENV, capture_output=True, text=True, timeout=timeout_s)


@pytest.mark.integration
def test_gap_states_the_parameter_files_note_once_like_an_error(tmp_path):
    csv = tmp_path / "cabin.csv"
    r = twin_run("emulate", "--scenario", "fig6_cabin_mode", "--to-file", csv,
                 "--duration", "16")
    assert r.returncode == 0, r.stderr
    r = twin_run("gap", csv, "--json")
    assert r.returncode == 0, r.stderr
    assert "UserWarning" not in r.stderr and "warnings.warn" not in r.stderr, r.stderr
    notes = [line for line in r.stderr.splitlines() if "triangle inequality" in line]
    assert len(notes) == 1, r.stderr
    assert notes[0].startswith("twin: warning: ") and "multi_rottweil.toml" in notes[0]


def test_a_warning_is_printed_once_per_message(capsys):
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.showwarning = _warning_printer()
        for _ in range(3):
            warnings.warn("the same note", UserWarning, stacklevel=1)
        warnings.warn("another note", UserWarning, stacklevel=1)
    assert capsys.readouterr().err == "twin: warning: the same note\n" \
                                      "twin: warning: another note\n"


@pytest.mark.parametrize("argv", [
    ["simulate", "--out", "{missing}/twin.csv"],
    ["simulate", "--plant-out", "{missing}/plant.csv"],
    ["comfort", str(EVA), "--plot", "{missing}/c.png"],
    ["comfort", str(EVA), "--report", "{missing}/r.html"],
    ["recording", "import", "in.csv", "{missing}/x.mcap"],
    ["recording", "export", "in.mcap", "{missing}/x.csv"],
    ["record", "{missing}/x.mcap", "--duration", "1"],
    ["emulate", "--to-file", "{missing}/x.csv", "--duration", "1"],
    ["ident", "synth", "{missing}/x.csv"],
    ["ident", "frf", str(EVA), "--plot", "{missing}/b.png"],
    ["ident", "frf", str(EVA), "--mat", "{missing}/r.mat"],
    ["ident", "fit", str(EVA), "--plot", "{missing}/b.png"],
    ["ident", "benchmark", "--out", "{missing}/bench"],
    ["gap", str(EVA), "--out", "{missing}/d.json"],
    ["gap", "benchmark", "--out", "{missing}/bench"],
])
def test_an_output_in_a_missing_folder_is_refused(tmp_path, capsys, argv):
    missing = tmp_path / "no" / "such"
    code = main([a.format(missing=missing) for a in argv])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.startswith("twin: error: output ") and f"folder {missing} does not exist" in err
    assert not (tmp_path / "no").exists(), "a missing folder must not be made"


@pytest.mark.integration
def test_the_refusal_as_a_process(tmp_path):
    r = twin_run("recording", "export", "in.mcap", tmp_path / "nope" / "out.csv")
    assert r.returncode == 2 and r.stderr.strip() == \
        f"twin: error: output {tmp_path}/nope/out.csv: folder {tmp_path}/nope does not " \
        f"exist (make it first)"
