"""The twin over a whole recording at once: the live twin's sledge-motion estimate and
integrator (:class:`~twin.live.car.CarTwin` steps the same two, batch by batch), here on
arrays, keeping every output and input sample the diagnosis needs.

Both carry their state across blocks, so the run differs from the live twin's only at
its start: the estimator's high-passes start on the whole recording's mean instead of
the first batch's, and the integrator at the equilibrium without inputs.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.gap.data import GapData
from twin.model import layout as L
from twin.model.car import CarModel
from twin.params import Params
from twin.sim.exponential import ExponentialStepper
from twin.sim.sledge_motion import LOOKAHEAD, SledgeMotionEstimator


@dataclass
class TwinReplay:
    """The twin's run over ``n`` samples (the recording but its last ``LOOKAHEAD``)."""

    U: np.ndarray  # (n, N_U) the model inputs per sample (layout twin.model.layout U_*)
    Y: np.ndarray  # (n, N_Y) the model outputs per sample (layout Y_*)
    measured: np.ndarray  # (n, 6) cabin IMU as recorded

    @property
    def predicted(self) -> np.ndarray:
        """(n, 6) the cabin IMU as the twin predicts it (eq. 4)."""
        return self.Y[:, L.Y_CABIN_F:L.Y_CABIN_F + 6]

    @property
    def residual(self) -> np.ndarray:
        return self.measured - self.predicted


def model_inputs(data: GapData, params: Params, model: CarModel | None = None) -> np.ndarray:
    """The twin's input samples (section 3.1: the sledge's motion from its IMU)."""
    model = model or CarModel(params, "twin")
    est = SledgeMotionEstimator(params, data.fs_hz)
    n = len(data) - LOOKAHEAD
    acc = data.travel[:n, 2]
    # one block: the estimator starts its high-passes on the block's mean, here the
    # whole recording's (the live twin has only its first batch, and its 0.02 Hz
    # high-passes then take half a minute to forget the start)
    q, qd, qdd = est.estimate(data.sledge[:n], acc, data.sledge[n:])
    return model.input_sequence(n, f_N=data.forces_N[:n], travel_acc_m_s2=acc, sledge_q=q,
                                sledge_qd=qd, sledge_qdd=qdd)


def replay(data: GapData, params: Params) -> TwinReplay:
    """Run the nonlinear twin (eq. 3, 4) over a recording's measured inputs."""
    model = CarModel(params, "twin")
    U = model_inputs(data, params, model)
    # from the equilibrium without inputs: a recording may start anywhere, and the
    # scoring skips the start ([analysis] settle_s)
    x0 = model.equilibrium(model.inputs())
    stepper = ExponentialStepper(model, 1.0 / data.fs_hz, x0=x0, u0=U[0])
    Y0 = model.evaluate(stepper.x, U[0])[1][None, :]
    Y = np.vstack([Y0, stepper.run(U[1:])])
    return TwinReplay(U, Y, data.cabin[:len(U)])
