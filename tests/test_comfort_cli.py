import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from twin.comfort import cli as comfort_cli
from twin.errors import InputError

# a copy of ../shared/data/eva625/2024F1447R01.txt (a real EVA-625 export)
EVA = Path(__file__).parent / "data" / "eva625" / "2024F1447R01.txt"


def run_cli(argv):
    """Run `twin comfort` through the same error handling as twin.cli.main."""
    parser = argparse.ArgumentParser(prog="twin")
    comfort_cli.register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["comfort", *argv])
    try:
        return args.func(args)
    except InputError as exc:
        print(f"twin: error: {exc}", file=sys.stderr)
        return 2


def write_plain(path, t, a, header="t,ax,ay,az"):
    rows = [header] + [f"{ti:.9g},{x:.9g},{y:.9g},{z:.9g}"
                       for ti, (x, y, z) in zip(t, a, strict=True)]
    path.write_text("\n".join(rows) + "\n")
    return path


def vib(n=2000, fs=500.0):
    t = np.arange(n) / fs
    a = 0.05 * np.column_stack([np.sin(2 * np.pi * 7 * t), np.sin(2 * np.pi * 3 * t),
                                np.sin(2 * np.pi * 11 * t)])
    return t, a


def test_json_is_one_object_with_contract_fields(tmp_path, capsys):
    t, a = vib()
    path = write_plain(tmp_path / "v.csv", t, a)
    assert run_cli([str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    for axis in "xyz":
        assert {"max_pkpk", "a95_pkpk", "rms_w"} <= set(out[axis])
    assert out["fs_hz"] == pytest.approx(500.0)
    assert out["motion"] is None  # vibration only: reported, motion absent
    assert "boundaries" in out


def test_interchange_csv_removes_gravity(tmp_path, capsys):
    t, a = vib()
    cols = {"t": t, "cabin_ax": a[:, 0], "cabin_ay": a[:, 1], "cabin_az": a[:, 2] + 9.80665}
    from twin.interchange import write_csv
    path = write_csv(tmp_path / "rec.csv", cols)
    assert run_cli([str(path), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["motion"] is None  # gravity removed: no "travel" from the 9.81 offset


@pytest.mark.slow
def test_table_and_plot(tmp_path, capsys):
    png = tmp_path / "p.png"
    assert run_cli([str(EVA), "--plot", str(png)]) == 0
    text = capsys.readouterr().out
    assert "A95" in text and "max jerk" in text
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("case,fragment", [
    ("empty", "empty file"),
    ("short", "need at least"),
    ("nan", "nan"),
    ("nonmonotonic", "time does not increase"),
    ("irregular", "irregular time"),
    ("units", "unknown units"),
    ("nomotion", "no travel detected"),
    ("format", "unknown format"),
    ("evimp1_rate", "sampling rate"),
])
def test_bad_input_one_line_exit_2(tmp_path, capsys, case, fragment):
    t, a = vib()
    path = tmp_path / f"{case}.csv"
    extra = []
    if case == "empty":
        path.write_text("")
    elif case == "short":
        write_plain(path, t[:10], a[:10])
    elif case == "nan":
        a[100, 1] = np.nan
        write_plain(path, t, a)
    elif case == "nonmonotonic":
        t[500] = t[498]
        write_plain(path, t, a)
    elif case == "irregular":
        t[500:] += 0.0007
        write_plain(path, t, a)
    elif case == "units":
        write_plain(path, t, a)
        extra = ["--units", "furlongs"]
    elif case == "nomotion":
        write_plain(path, t, a)
        extra = ["--motion", "require"]
    elif case == "format":
        path.write_text("hello,world\n1,2\n")
    elif case == "evimp1_rate":
        path.write_text("EVIMP1\nfast\n1 2 3 4\n")
    assert run_cli([str(path), *extra]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("twin: error: ") and "\n" not in err
    assert fragment in err.lower()


def test_irregular_time_resampled_only_when_asked(tmp_path, capsys):
    t, a = vib()
    t[500:] += 0.0007
    path = write_plain(tmp_path / "irr.csv", t, a)
    assert run_cli([str(path), "--resample", "500", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["resampled"] is True


@pytest.mark.integration
def test_real_subprocess_exit_code_and_stdout(tmp_path):
    bad = tmp_path / "bad.txt"
    bad.write_text("EVIMP1\n256\n1 2\n")
    code = ("import sys; from twin.cli import main; sys.exit(main(sys.argv[1:]))")
    p = subprocess.run([sys.executable, "-c", code, "comfort", str(bad)], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2
    assert p.stderr.startswith("twin: error:") and "Traceback" not in p.stderr
    p = subprocess.run([sys.executable, "-c", code, "comfort", str(EVA), "--json"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0
    assert json.loads(p.stdout)["fs_hz"] == 256.0


@pytest.mark.integration
def test_subprocess_through_comfort_cli_module(tmp_path):
    """A real process even before the model's command modules exist."""
    bad = tmp_path / "bad.txt"
    bad.write_text("EVIMP1\n256\n1 2\n")
    code = ("import argparse, sys\n"
            "from twin.comfort import cli\n"
            "from twin.errors import InputError\n"
            "p = argparse.ArgumentParser(prog='twin')\n"
            "cli.register(p.add_subparsers(dest='c'))\n"
            "a = p.parse_args(sys.argv[1:])\n"
            "try:\n    sys.exit(a.func(a))\n"
            "except InputError as e:\n    print('twin: error:', e, file=sys.stderr); sys.exit(2)\n")
    p = subprocess.run([sys.executable, "-c", code, "comfort", str(bad)], capture_output=True,
                       text=True, timeout=60)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert "need at least" in p.stderr


def test_config_unknown_key_and_wrong_type(tmp_path):
    from twin.comfort.config import default_path, load_config
    text = default_path().read_text()
    bad = tmp_path / "c.toml"
    bad.write_text(text.replace("lowpass_hz = 10.0", "lowpass_hz = 10.0\nlowpas_hz = 3"))
    with pytest.raises(InputError, match="unknown key 'motion.lowpas_hz'"):
        load_config(bad)
    bad.write_text(text.replace("lowpass_hz = 10.0", 'lowpass_hz = "ten"'))
    with pytest.raises(InputError,
                       match=r"key 'motion.lowpass_hz' = 'ten': expected a finite number > 0"):
        load_config(bad)


def test_bench_runs_at_tiny_size():
    from twin.comfort.bench import run
    r = run(repeats=1, duration_s=30.0)
    assert r["median_s"] > 0 and r["ratio_to_baseline"] > 0
