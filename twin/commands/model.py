"""``twin model modes|frf|linear``: the linearized model (eq. 5, 6) of a parameter set."""

from __future__ import annotations

import argparse

import numpy as np

from twin.commands.common import add_json_option, add_params_option, help_text, load_params, table
from twin.errors import InputError
from twin.model.car import CarModel
from twin.model.linear import INPUTS, OUTPUT_POINTS, linearize


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("model", help="the linearized car model", **help_text(
        "The car model of a parameter set, linearized about its static equilibrium "
        "(eq. 5, 6): modes, frequency responses and matrices.",
        "twin model modes"))
    msub = p.add_subparsers(dest="model_command", metavar="ACTION", required=True)
    modes = msub.add_parser("modes", help="natural frequencies, damping ratios, mode shapes",
                            **help_text(
        "Natural frequencies, damping ratios and mode shapes of the linearized model: the "
        "twin's 3 DOF (sledge at rest) or the free 9-DOF car.",
        "twin model modes", "twin model modes --variant free --json"))
    frf = msub.add_parser("frf", help="linear frequency response from f1 or f2 to a point",
                          **help_text(
        "Frequency response of the linearized model from one actuator force (f1 or f2) to "
        "the acceleration of a point, in m/s^2 per N, on a grid from --f-min-hz to "
        "--f-max-hz.",
        "twin model frf", "twin model frf --input f2 --point P0 --f-min-hz 5 --f-max-hz 25"))
    lin = msub.add_parser("linear", help="M_lin, K_lin, D_lin, B_lin and the gravity terms",
                          **help_text(
        "The linearized matrices M_lin, K_lin, D_lin and B_lin, and the gravity terms that "
        "the paper's eq. (6) drops.",
        "twin model linear", "twin model linear --variant free --json"))
    for q in (modes, frf, lin):
        add_params_option(q)
        add_json_option(q)
        q.add_argument("--variant", choices=("twin", "free"), default="twin",
                       help="twin: 3 DOF, sledge at rest (default); free: 9 DOF")
    frf.add_argument("--input", choices=sorted(INPUTS), default="f1")
    frf.add_argument("--point", choices=sorted(OUTPUT_POINTS), default="P0")
    frf.add_argument("--f-min-hz", type=float, default=1.0)
    frf.add_argument("--f-max-hz", type=float, default=30.0)
    frf.add_argument("--f-step-hz", type=float, default=0.5)
    modes.set_defaults(func=run_modes)
    frf.set_defaults(func=run_frf)
    lin.set_defaults(func=run_linear)


def _linear(args):
    model = CarModel(load_params(args), args.variant)
    return model, linearize(model)


def run_modes(args: argparse.Namespace) -> int:
    model, lin = _linear(args)
    modes = lin.modes()
    eq = model.describe_state(lin.x_eq)
    if args.json:
        from twin.cli import print_json
        print_json({
            "variant": args.variant, "coordinates": list(model.coordinates),
            "modes": [{"f_hz": m.f_hz, "zeta": m.zeta, "f_damped_hz": m.f_damped_hz,
                       "shape": m.shape.tolist()} for m in modes],
            "equilibrium": eq})
        return 0
    print(f"modes of the {args.variant} variant, linearized about the static equilibrium\n")
    print(table([[f"{m.f_hz:.3f}", f"{m.zeta:.4f}",
                  " ".join(f"{s:+.3f}" for s in m.shape)] for m in modes],
                ["f (Hz)", "zeta", "shape [" + ", ".join(model.coordinates) + "]"]))
    print("\nequilibrium: " + ", ".join(f"{k} = {v:.6g}" for k, v in eq.items()))
    return 0


def run_frf(args: argparse.Namespace) -> int:
    if not (0 < args.f_min_hz <= args.f_max_hz) or args.f_step_hz <= 0:
        raise InputError(f"frequency grid {args.f_min_hz}..{args.f_max_hz} Hz step "
                         f"{args.f_step_hz} Hz: need 0 < min <= max and step > 0")
    n = int(round((args.f_max_hz - args.f_min_hz) / args.f_step_hz)) + 1
    f = args.f_min_hz + args.f_step_hz * np.arange(n)
    _, lin = _linear(args)
    H = lin.frf(f, args.input, args.point)
    if args.json:
        from twin.cli import print_json
        out = {"input": args.input, "point": args.point,
               "unit": "m/s^2 per N", "axes": OUTPUT_POINTS[args.point][1],
               "f_hz": f.tolist()}
        for k, ax in enumerate(("ax", "ay", "az")):
            out[ax] = [[float(h.real), float(h.imag)] for h in H[:, k]]
        print_json(out)
        return 0
    print(f"{OUTPUT_POINTS[args.point][1]} per newton of {args.input} (m/s^2/N)\n")
    rows = [[f"{fk:.2f}"] + [f"{abs(h):.4e} {np.degrees(np.angle(h)):+7.1f}°" for h in Hk]
            for fk, Hk in zip(f, H, strict=True)]
    print(table(rows, ["f (Hz)", "|ax| phase", "|ay| phase", "|az| phase"]))
    return 0


def run_linear(args: argparse.Namespace) -> int:
    model, lin = _linear(args)
    mats = {"M_lin": lin.M, "K_lin": lin.K, "D_lin": lin.D, "B_lin": lin.B}
    if not model.free:
        mats["K_gravity"] = lin.K_gravity
    if args.json:
        from twin.cli import print_json
        print_json({"coordinates": list(model.coordinates),
                    "units": {"M_lin": "kg m^2 (rad), kg (m)", "K_lin": "N m/rad, N/m",
                              "D_lin": "N m s/rad, N s/m", "B_lin": "N m/N, N/N"},
                    **{k: v.tolist() for k, v in mats.items()}})
        return 0
    np.set_printoptions(precision=5, suppress=False, linewidth=120)
    print("coordinates: " + ", ".join(model.coordinates))
    for k, v in mats.items():
        print(f"\n{k} =\n{v}")
    if not model.free:
        print("\nK_gravity = K_lin - diag(c): the terms the paper's eq. (6) drops")
    return 0
