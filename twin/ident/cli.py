"""``twin ident frf|fit|synth``: stepped-sine identification of the bearing from a recording."""

from __future__ import annotations

import argparse

from twin.commands.common import help_text, load_params
from twin.errors import InputError


def register(subparsers) -> None:
    """Add the ``ident`` command group."""
    p = subparsers.add_parser("ident", help="identify the bearing stiffness and damping "
                                            "from a stepped-sine recording", **help_text(
        "Stepped-sine identification of the bearing's stiffness c and damping d: frequency "
        "responses of a recording (frf), their gray-box fit (fit), a model-made recording "
        "(synth) and the blind check on the MuJoCo plant (benchmark).",
        "twin ident synth /tmp/sine.csv", "twin ident fit /tmp/sine.csv"))
    sub = p.add_subparsers(dest="ident_command", metavar="WHAT", required=True)
    frf = sub.add_parser("frf", help="frequency responses by orthogonal correlation",
                         **help_text(
        "Frequency responses from each actuator force to the cabin IMU, by orthogonal "
        "correlation on the settled part of every step, with standard errors and "
        "harmonic distortion; a linearity check between amplitudes.",
        "twin ident synth /tmp/sine.csv", "twin ident frf /tmp/sine.csv --json"))
    _common(frf)
    frf.add_argument("--mat", metavar="FILE.mat",
                     help="write the responses for MATLAB's idfrd (R ny x nu x nf, w rad/s, "
                          "Ts; see twin.ident.matfile)")
    frf.set_defaults(func=run_frf)
    ft = sub.add_parser("fit", help="gray-box fit of c and d (eq. 5) to the responses",
                        **help_text(
        "Gray-box fit of the bearing's c and d (eq. 5) to the frequency responses of a "
        "recording, with 95 % intervals, the fitted modes and a usable/unusable verdict.",
        "twin ident synth /tmp/sine.csv", "twin ident fit /tmp/sine.csv --tied"))
    _common(ft)
    ft.add_argument("--tied", action="store_true",
                    help="one damping law for all axes (config fit.tied_form)")
    ft.add_argument("--params", metavar="TOML", help="parameter set: geometry, masses, start")
    ft.set_defaults(func=run_fit)
    sy = sub.add_parser("synth", help="write a stepped-sine recording made by the model",
                        **help_text(
        "Write a stepped-sine recording (CSV interchange) simulated by the model of a "
        "parameter set, with the plan of config/ident.toml and IMU and force noise.",
        "twin ident synth /tmp/sine.csv", "twin ident synth /tmp/sine1.csv --actuator 1 "
        "--seed 3 --json"))
    sy.add_argument("out", help="output CSV (interchange format)")
    sy.add_argument("--actuator", choices=("1", "2", "both"),
                    help="the actuator(s) excited (default config plan.actuator)")
    sy.add_argument("--noise", type=float, metavar="M/S2",
                    help="IMU noise RMS (default config noise.imu_rms_mps2)")
    sy.add_argument("--force-noise", type=float, metavar="N",
                    help="force noise RMS (default config noise.force_rms_N)")
    sy.add_argument("--seed", type=int)
    sy.add_argument("--params", metavar="TOML", help="parameter set of the simulated car")
    sy.add_argument("--config", help="ident TOML (default config/ident.toml)")
    sy.add_argument("--json", action="store_true", help="print one JSON object")
    sy.set_defaults(func=run_synth)
    from twin.ident import accuracy_cli
    accuracy_cli.register(sub)


def _common(p) -> None:
    p.add_argument("file", help="recording: interchange CSV with t, f1, f2, cabin_ax..az "
                                "(and sledge_ax..gz: the sledge's motion as an input)")
    p.add_argument("--config", help="ident TOML (default config/ident.toml)")
    p.add_argument("--settle-s", type=float, help="settle time skipped per step (default "
                                                  "detect.settle_s: 'auto', from the steps "
                                                  "and the start parameters' slowest mode)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="FILE.png", help="write a Bode plot as PNG")


def _responses(args):
    from twin.ident.config import load_config
    from twin.ident.pipeline import estimate_file

    cfg = load_config(args.config)
    if args.settle_s is not None:
        if args.settle_s < 0:
            raise InputError(f"--settle-s must be >= 0, got {args.settle_s}")
        cfg["detect"]["settle_s"] = args.settle_s
    responses, notes = estimate_file(args.file, cfg, load_params(args))
    return cfg, responses, notes



def _warn(notes) -> None:
    """Warnings of the text output go to stderr, one a line."""
    import sys
    for n in notes:
        print(f"twin: warning: {n}", file=sys.stderr)  # as twin.cli prints warnings


def run_frf(args: argparse.Namespace) -> int:
    from twin.ident.linearity import linearity

    cfg, responses, notes = _responses(args)
    lin = linearity(responses, cfg["fit"])
    notes = notes + lin["warnings"]
    if args.plot:
        from twin.ident.plot import bode
        bode(responses, args.plot)
    if args.mat:
        from twin.ident.matfile import write_mat
        write_mat(responses, args.mat)
    if args.json:
        from twin.cli import print_json
        print_json({"responses": [r.to_dict() for r in responses], "linearity": lin,
                    "warnings": notes})
        return 0
    _warn(notes)
    for r in responses:
        print(f"experiment {r.experiment}: actuator {r.actuator} at {r.amplitude_N:.4g} N, "
              f"{len(r.f_hz)} steps, {r.f_hz.min():.3g} to {r.f_hz.max():.3g} Hz")
        print("   f_hz  " + "  ".join(f"|G_{c}| (m/s^2/N)  se      thd" for c in r.channels))
        for i, f in enumerate(r.f_hz):
            cells = "  ".join(f"{abs(r.G[i, k]):.4e}  {r.stderr[i, k]:.1e}  {r.thd[i, k]:.1e}"
                              for k in range(3))
            print(f"{f:7.3f}  {cells}")
    return 0


def run_fit(args: argparse.Namespace) -> int:
    from twin.ident.pipeline import fit_and_judge

    cfg, responses, _ = _responses(args)  # the estimate's notes come with the fit's
    params = load_params(args)
    result, verdict = fit_and_judge(responses, params, cfg,
                                    tied=cfg["fit"]["tied_form"] if args.tied else None)
    if args.plot:
        from twin.ident.plot import bode
        bode(responses, args.plot, result)
    out = result.to_dict()
    if args.json:
        from twin.cli import print_json
        print_json({**out, "usable": verdict["usable"],
                    "unusable_reasons": verdict["reasons"]})
        return 0
    print(f"fit ({'tied: ' + result.tied if result.tied else 'free'}), chi2 {result.cost:.4g} "
          f"for {result.dof} dof, {result.wall_s:.3f} s")
    for k, v in result.params.items():
        lo, hi = result.ci95[k]
        unit = "N m/rad" if k.startswith("c") else "N m s/rad"
        print(f"  {k:8s} {v:12.5g} {unit:10s} 95 % [{lo:.5g}, {hi:.5g}]")
    for k, v in result.extra.items():
        print(f"  {k:8s} {v:12.5g}")
    for j, m in enumerate(result.modes):
        print(f"  mode {j + 1}: {m.f_hz:.4f} Hz, zeta {m.zeta:.4f}")
    _warn(result.warnings)
    print("usable: yes" if verdict["usable"]
          else f"usable: no ({'; '.join(verdict['reasons'])})")
    return 0


def run_synth(args: argparse.Namespace) -> int:
    from twin.ident import synth
    from twin.ident.config import load_config
    from twin.ident.plan import plan_for_model
    from twin.interchange import write_csv
    from twin.model.car import CarModel
    from twin.model.linear import linearize

    cfg = load_config(args.config)
    params = load_params(args)
    noise = cfg["noise"]
    imu = noise["imu_rms_mps2"] if args.noise is None else args.noise
    fn = noise["force_rms_N"] if args.force_noise is None else args.force_noise
    if imu < 0 or fn < 0:
        raise InputError("--noise and --force-noise must be >= 0")
    plan = plan_for_model(cfg["plan"], linearize(CarModel(params)), cfg["detect"]["settle_s"])
    actuator = args.actuator or cfg["plan"]["actuator"]
    acts = (1, 2) if actuator == "both" else (int(actuator),)
    cols = synth.simulate(plan, params, acts, cfg["plan"]["fs_hz"], cfg["synth"]["oversample"])
    cols = synth.add_noise(cols, imu, fn, noise["seed"] if args.seed is None else args.seed)
    path = write_csv(args.out, cols)
    info = {"file": str(path), "samples": len(cols["t"]), "duration_s": float(cols["t"][-1]),
            "actuators": list(acts), "imu_rms_mps2": imu, "force_rms_N": fn,
            "plan": plan.to_dict()}
    if args.json:
        from twin.cli import print_json
        print_json(info)
    else:
        print(f"wrote {path}: {info['samples']} samples, {info['duration_s']:.1f} s, "
              f"actuator(s) {acts}, IMU noise {imu} m/s^2 RMS")
    return 0
