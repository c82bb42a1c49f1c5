"""A fixed-step stepper for inputs that arrive sample by sample, as from a stream.

The stepper holds the state at the last sample. Each new input sample advances it by
one step with RK4 (:mod:`twin.sim.rk4`) and returns the outputs at that sample; a block
of samples advances it in one compiled call. Its state can be saved and restored, so a
twin that restarts resumes where it stopped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.errors import InputError
from twin.model import layout as L
from twin.model.car import CarModel
from twin.sim.rk4 import rk4_run


@dataclass
class StepperState:
    """What a stepper needs to resume: time, state and the last input sample."""

    t_s: float
    x: np.ndarray
    u_last: np.ndarray

    def to_dict(self) -> dict:
        return {"t_s": self.t_s, "x": self.x.tolist(), "u_last": self.u_last.tolist()}

    @classmethod
    def from_dict(cls, d: dict) -> StepperState:
        return cls(float(d["t_s"]), np.asarray(d["x"], float), np.asarray(d["u_last"], float))


class Stepper:
    """Fixed-step RK4 over sampled inputs.

    Parameters
    ----------
    model : CarModel
    dt_s : float
        Sampling interval of the inputs (the step size).
    x0 : array, optional
        Initial state; default the static equilibrium under ``u0``.
    u0 : array, optional
        The input sample at ``t0_s`` (default: all zero).
    t0_s : float
    sledge_hold : {"hermite5", "linear"}
        How the prescribed sledge motion is interpolated inside a step (see
        :func:`twin.sim.rk4.interpolate_inputs`): the quintic for exact trajectories,
        linear for estimated ones.
    """

    def __init__(self, model: CarModel, dt_s: float, x0=None, u0=None, t0_s: float = 0.0,
                 sledge_hold: str = "hermite5"):
        if sledge_hold not in ("hermite5", "linear"):
            raise InputError(f"sledge_hold {sledge_hold!r}: 'hermite5' or 'linear'")
        self.hermite = sledge_hold == "hermite5"
        if not (dt_s > 0 and np.isfinite(dt_s)):
            raise InputError(f"step size must be a positive number of seconds, got {dt_s}")
        self.model = model
        self.dt_s = float(dt_s)
        u0 = model.inputs() if u0 is None else np.asarray(u0, float)
        x0 = model.equilibrium(u0) if x0 is None else np.asarray(x0, float)
        if x0.shape != (model.nx,):
            raise InputError(f"initial state has shape {x0.shape}, model needs ({model.nx},)")
        self.x = x0.copy()
        self.t_s = float(t0_s)
        self.u_last = u0.copy()
        nx = model.nx
        self._k = [np.zeros(nx) for _ in range(4)]
        self._xs = np.zeros(nx)
        self._us = np.zeros(L.N_U)
        self._ydummy = np.zeros(L.N_Y)
        self._useq = np.zeros((2, L.N_U))
        self._y1 = np.zeros((1, L.N_Y))
        self._no_states = np.zeros((0, 2 * nx))
        self._useq_block = np.zeros((0, L.N_U))
        # x' at (x, u_last) is left in self._k[0] by every run: the next run starts from it
        self._derivative_valid = False

    def _run(self, useq: np.ndarray, Y: np.ndarray, XX: np.ndarray | None = None) -> None:
        ws = self.model.ws
        k1, k2, k3, k4 = self._k
        rk4_run(ws.free, self.x, useq, self.dt_s, self.model.P, ws.J, ws.G, ws.Bw, ws.M,
                ws.rhs, ws.qdd, k1, k2, k3, k4, self._xs, self._us, self._ydummy, Y,
                self._no_states if XX is None else XX, self.hermite, self._derivative_valid)
        self._derivative_valid = True

    def step(self, u: np.ndarray) -> np.ndarray:
        """Advance one sample to ``u`` (the input at t + dt); return the outputs there."""
        self._useq[0] = self.u_last
        self._useq[1] = u
        self._run(self._useq, self._y1)
        self.u_last[:] = u
        self.t_s += self.dt_s
        return self._y1[0].copy()

    def run(self, U: np.ndarray, states: bool = False):
        """Advance over a block of samples (rows of ``U``); return their outputs (rows),
        and with ``states`` also ``[x, x']`` at each of them (rows)."""
        U = np.asarray(U, dtype=float)
        if U.ndim != 2 or U.shape[1] != L.N_U:
            raise InputError(f"input block has shape {U.shape}, need (n, {L.N_U})")
        if self._useq_block.shape[0] != len(U) + 1:  # blocks keep their size on a stream
            self._useq_block = np.empty((len(U) + 1, L.N_U))
        useq = self._useq_block
        useq[0] = self.u_last
        useq[1:] = U
        Y = np.empty((len(U), L.N_Y))
        XX = np.empty((len(U), 2 * self.model.nx)) if states else None
        if len(U):
            self._run(useq, Y, XX)
            self.u_last[:] = U[-1]
            self.t_s += self.dt_s * len(U)
        return (Y, XX) if states else Y

    @property
    def derivative(self) -> np.ndarray:
        """x' at the last sample (the first stage of the next step)."""
        return self._k[0]

    def save(self) -> StepperState:
        return StepperState(self.t_s, self.x.copy(), self.u_last.copy())

    def restore(self, state: StepperState) -> None:
        if state.x.shape != self.x.shape:
            raise InputError(f"saved state has {state.x.size} entries, model needs {self.x.size}")
        self.t_s, self.x[:], self.u_last[:] = state.t_s, state.x, state.u_last
        self._derivative_valid = False
