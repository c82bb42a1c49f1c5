"""``twin simulate``: run an experiment (default: the paper's Fig. 6) and write CSV."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from twin.commands.common import add_json_option, add_params_option, help_text, load_params
from twin.interchange import write_csv
from twin.sim.experiments import load_experiment, run_experiment

DEFAULT_OUT = "out/fig6_twin.csv"
DEFAULT_PLANT_OUT = "out/fig6_plant.csv"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("simulate", help="simulate an experiment (default: Fig. 6)", **help_text(
        "Run an experiment (its force inputs and sledge motion) through the nonlinear twin "
        "and, when the experiment asks for it, the free-sledge plant, and write each as a "
        "CSV interchange file. A folder named in --out or --plant-out must exist; the "
        "default out/ is made.",
        "twin simulate",
        "twin simulate config/experiments/fig6.toml --out /tmp/fig6_twin.csv "
        "--plant-out /tmp/fig6_plant.csv --json"))
    p.add_argument("experiment", nargs="?", default=None,
                   help="experiment TOML (default: config/experiments/fig6.toml)")
    add_params_option(p)
    add_json_option(p)
    p.add_argument("--out", default=None,
                   help=f"CSV of the twin's prediction (interchange format; default "
                        f"{DEFAULT_OUT})")
    p.add_argument("--plant-out", default=None,
                   help=f"CSV of the free-sledge plant, when the experiment runs it "
                        f"(default {DEFAULT_PLANT_OUT})")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    exp = load_experiment(args.experiment)
    params = load_params(args)
    result = run_experiment(exp, params)
    written = {"twin_csv": str(write_csv(args.out or DEFAULT_OUT, result.columns))}
    if result.plant_columns is not None:
        written["plant_csv"] = str(write_csv(args.plant_out or DEFAULT_PLANT_OUT,
                                                 result.plant_columns))
    duration = result.samples / exp.fs_hz
    summary = {
        "experiment": exp.name, "source": exp.source, **written,
        "samples": result.samples, "fs_hz": exp.fs_hz, "duration_s": duration,
        "wall_s": result.wall_s, "realtime_factor": duration / result.wall_s,
        "cabin_acc_peak_m_s2": {ax: float(np.max(np.abs(
            result.columns[f"cabin_{ax}"] - np.mean(result.columns[f"cabin_{ax}"]))))
            for ax in ("ax", "ay", "az")},
    }
    if result.plant_columns is not None:
        summary["twin_vs_plant_max_abs_m_s2"] = {
            ax: float(np.max(np.abs(result.columns[f"cabin_{ax}"]
                                    - result.plant_columns[f"cabin_{ax}"])))
            for ax in ("ax", "ay", "az")}
    if args.json:
        from twin.cli import print_json
        print_json(summary)
        return 0
    print(f"{exp.name}\n  {result.samples} samples at {exp.fs_hz:g} Hz ({duration:.1f} s) in "
          f"{result.wall_s:.2f} s wall")
    for key, path in written.items():
        print(f"  {key}: {Path(path)}")
    peaks = summary["cabin_acc_peak_m_s2"]
    print("  cabin IMU peak (about its mean): " +
          ", ".join(f"{k} {v:.3f} m/s^2" for k, v in peaks.items()))
    if "twin_vs_plant_max_abs_m_s2" in summary:
        print("  twin vs free-sledge plant, max |difference|: " + ", ".join(
            f"{k} {v:.2e} m/s^2" for k, v in summary["twin_vs_plant_max_abs_m_s2"].items()))
    return 0
