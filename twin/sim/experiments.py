"""Runnable experiments: stepped-sine excitation of the car (the paper's Fig. 6).

An experiment file (``config/experiments/*.toml``) names the excitation and the run;
:func:`run_experiment` simulates it and returns columns in the CSV interchange format
of docs/architecture.md, so the result can be replayed, compared or rated like a recording.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from twin import params as params_mod
from twin.errors import InputError
from twin.model import layout as L
from twin.model.car import CarModel
from twin.sim.stepper import Stepper
from twin.tomlconfig import Choice, Integer, ListOf, Number, read_toml, validate_sections

EXPERIMENT_SCHEMA = "multi-twin.experiment.v1"


@dataclass
class Experiment:
    name: str
    actuator: int
    amplitude_N: float
    frequencies_hz: list[float]
    step_duration_s: float
    ramp_s: float
    fs_hz: float
    sledge: str
    source: str


def default_experiment_path() -> Path:
    return params_mod.config_dir() / "experiments" / "fig6.toml"


# the kinds of twin.tomlconfig; the cross-key rules are in _check
SCHEMA = {
    "excitation": {"actuator": Integer(choices=(1, 2)), "amplitude_N": Number(),
                   "frequencies_hz": ListOf(Number(), min_len=1),
                   "step_duration_s": Number(), "ramp_s": Number("non_negative")},
    "run": {"fs_hz": Number(), "sledge": Choice(("rest", "free"))},
}


def load_experiment(path: str | Path | None = None) -> Experiment:
    """Load and check an experiment file; errors name the file and the key."""
    path = Path(path) if path is not None else default_experiment_path()
    raw = read_toml(path)
    if raw.get("schema") != EXPERIMENT_SCHEMA:
        raise InputError(f"{path}: key 'schema': expected {EXPERIMENT_SCHEMA!r}")
    v = validate_sections(raw, SCHEMA, str(path), extra_top_level=("schema", "name"))
    exc_, run = v["excitation"], v["run"]
    exp = Experiment(str(raw.get("name", path.stem)), exc_["actuator"], exc_["amplitude_N"],
                     exc_["frequencies_hz"], exc_["step_duration_s"], exc_["ramp_s"],
                     run["fs_hz"], run["sledge"], str(path))
    _check(exp, path)
    return exp


def _check(exp: Experiment, path: Path) -> None:
    """The rules between keys."""
    if max(exp.frequencies_hz) >= exp.fs_hz / 4:
        raise InputError(f"{path}: key 'excitation.frequencies_hz': must stay below fs/4 = "
                         f"{exp.fs_hz / 4} Hz")
    if exp.step_duration_s <= 2 * exp.ramp_s:
        raise InputError(f"{path}: key 'excitation.step_duration_s': must exceed twice the "
                         "ramp")


def stepped_sine(frequencies_hz, amplitude_N: float, step_duration_s: float, ramp_s: float,
                 fs_hz: float):
    """A stepped sine: each frequency for ``step_duration_s``, its amplitude ramped in
    and out with a raised cosine over ``ramp_s``, starting at zero phase.

    Returns ``(t_s, force_N, step_index)``; ``step_index`` is -1 on no sample.
    """
    n_step = int(round(step_duration_s * fs_hz))
    tau = np.arange(n_step) / fs_hz
    n_ramp = int(round(ramp_s * fs_hz))
    env = np.ones(n_step)
    if n_ramp:
        rise = 0.5 - 0.5 * np.cos(np.pi * np.arange(n_ramp) / n_ramp)
        env[:n_ramp] = rise
        env[-n_ramp:] = rise[::-1]
    force = np.concatenate([amplitude_N * env * np.sin(2 * np.pi * f * tau)
                            for f in frequencies_hz])
    index = np.repeat(np.arange(len(frequencies_hz)), n_step)
    force = np.concatenate([[0.0], force])
    index = np.concatenate([[-1], index])
    return np.arange(len(force)) / fs_hz, force, index


def interchange_columns(t: np.ndarray, U: np.ndarray, Y: np.ndarray,
                        prefix_cabin: str = "cabin", prefix_sledge: str = "sledge") -> dict:
    """Model inputs and outputs as CSV interchange columns (docs/architecture.md)."""
    cols = {"t": t, "f1": U[:, L.U_F], "f2": U[:, L.U_F + 1], "a": U[:, L.U_TRAVEL_ACC]}
    for k, c in enumerate(("ax", "ay", "az", "gx", "gy", "gz")):
        cols[f"{prefix_cabin}_{c}"] = Y[:, L.Y_CABIN_F + k]
        cols[f"{prefix_sledge}_{c}"] = Y[:, L.Y_SLEDGE_F + k]
    return cols


@dataclass
class ExperimentResult:
    columns: dict  # interchange columns of the twin's prediction
    plant_columns: dict | None  # the free-sledge plant's outputs, when it ran
    wall_s: float
    samples: int


def run_experiment(exp: Experiment, params: params_mod.Params | None = None
                   ) -> ExperimentResult:
    """Simulate an experiment; the twin (3 DOF) always runs, the plant when asked."""
    params = params if params is not None else params_mod.load()
    t, force, _ = stepped_sine(exp.frequencies_hz, exp.amplitude_N, exp.step_duration_s,
                               exp.ramp_s, exp.fs_hz)
    f = np.zeros((len(t), 2))
    f[:, exp.actuator - 1] = force
    dt = 1.0 / exp.fs_hz
    twin = CarModel(params, "twin")
    start = time.perf_counter()
    plant_cols = None
    if exp.sledge == "free":
        plant = CarModel(params, "free")
        Up = plant.input_sequence(len(t), f_N=f)
        sp = Stepper(plant, dt, u0=Up[0])
        x0p = sp.x.copy()
        xd0p, y0p = plant.evaluate(x0p, Up[0])
        Yrest, XX = sp.run(Up[1:], states=True)
        Yp = np.vstack([y0p, Yrest])
        X = np.vstack([np.concatenate([x0p, xd0p]), XX])  # [q, q', q', q''] per sample
        nxp = plant.nx
        Ut = twin.input_sequence(len(t), f_N=f, sledge_q=X[:, :6], sledge_qd=X[:, 9:15],
                                 sledge_qdd=X[:, nxp + 9:nxp + 15])
        plant_cols = interchange_columns(t, Up, Yp)
        x0 = twin.state(X[0, 6:9], X[0, 15:18])
    else:
        Ut = twin.input_sequence(len(t), f_N=f)
        x0 = None
    st = Stepper(twin, dt, x0=x0, u0=Ut[0])
    Y = np.empty((len(t), L.N_Y))
    Y[0] = twin.evaluate(st.x, Ut[0])[1]
    Y[1:] = st.run(Ut[1:])
    wall = time.perf_counter() - start
    return ExperimentResult(interchange_columns(t, Ut, Y), plant_cols, wall, len(t))
