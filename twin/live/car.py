"""One car's running twin: aligned samples in, predicted cabin IMU and residual out.

Plain numpy: it takes decoded batches and returns output batches; the zenoh side is in
:mod:`twin.live.runner`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from twin.live.align import COLUMNS, Aligner
from twin.model import layout as L
from twin.model.car import CarModel
from twin.params import Params
from twin.sim.exponential import ExponentialStepper
from twin.sim.sledge_motion import LOOKAHEAD, SledgeMotionEstimator

N_INPUTS = 11  # columns of TwinOutput.inputs
# the measured force (N) is the first column of each actuator's state
FORCE_COLUMNS = [COLUMNS["actuator1"].start, COLUMNS["actuator2"].start]


@dataclass
class TwinOutput:
    t0_ns: int
    dt_ns: int
    predicted: np.ndarray  # (n, 6) cabin IMU as the twin predicts it
    residual: np.ndarray  # (n, 6) measured minus predicted
    measured: np.ndarray  # (n, 6)
    x_end: np.ndarray  # twin state after the last sample: frame q (3, rad), q' (3, rad/s)
    sledge_q_end: np.ndarray  # sledge x, y, z (m), alpha, beta, gamma (rad), last sample
    forces_end_N: np.ndarray  # f1, f2 at the last sample
    stroke_end_m: np.ndarray  # l1, l2 at the last sample
    travel_end: np.ndarray  # travel position s (m), speed (m/s), acceleration (m/s^2)
    # (n, 11) what the twin was driven by, row-aligned with measured: the sledge IMU
    # (ax ay az m/s^2, gx gy gz rad/s), forces f1 f2 (N), travel s (m), v (m/s), a (m/s^2);
    # the gap diagnosis needs them. Empty when a caller builds an output by hand.
    inputs: np.ndarray = field(default_factory=lambda: np.zeros((0, N_INPUTS)))

    @property
    def published(self) -> np.ndarray:
        """(n, 12) the prediction and the residual side by side: the batch a twin
        publishes (:data:`twin.bus.wire.TWIN_OUTPUT`)."""
        return np.hstack([self.predicted, self.residual])

    @property
    def t_end_ns(self) -> int:
        """Time of the block's last sample (ns)."""
        return self.t0_ns + self.dt_ns * (len(self.residual) - 1)


@dataclass
class Health:
    samples: int = 0
    resets: int = 0


class CarTwin:
    """The 3-DOF twin of one car, stepped on the measured forces and sledge motion."""

    def __init__(self, params: Params, dt_ns: int, max_wait: int = 40):
        self.params = params
        self.dt_ns = dt_ns
        self.fs_hz = 1e9 / dt_ns
        self.model = CarModel(params, "twin")
        self.aligner = Aligner(dt_ns, max_wait)
        self.estimator = SledgeMotionEstimator(params, self.fs_hz)
        self.stepper: ExponentialStepper | None = None
        self.pending: np.ndarray | None = None  # released rows not stepped yet
        self.pending_k0 = 0
        self.health = Health()

    def add(self, stream: str, t0_ns: int, data: np.ndarray) -> None:
        self.aligner.add(stream, t0_ns, data)

    def process(self) -> TwinOutput | None:
        """Step over every released sample but the last ``LOOKAHEAD`` (the sledge's
        angular acceleration needs them); None when nothing is ready. One call takes
        everything the aligner can release, so a second one before the next
        :meth:`add` returns None."""
        ready = self.aligner.release()
        if ready is not None:
            k0, rows = ready
            if self.pending is None:
                self.pending_k0, self.pending = k0, rows
            else:
                self.pending = np.vstack([self.pending, rows])
        if self.pending is None or len(self.pending) <= LOOKAHEAD:
            return None
        block = self.pending
        n = len(block) - LOOKAHEAD
        k0 = self.pending_k0
        self.pending = block[n:]
        self.pending_k0 = k0 + n
        rows = block[:n]
        sledge = rows[:, COLUMNS["sledge"]]
        travel = rows[:, COLUMNS["travel"]]
        travel_acc = travel[:, 2]
        q, qd, qdd = self.estimator.estimate(sledge, travel_acc,
                                             block[n:, COLUMNS["sledge"]])
        forces = rows[:, FORCE_COLUMNS]
        U = self.model.input_sequence(n, f_N=forces, travel_acc_m_s2=travel_acc, sledge_q=q,
                                      sledge_qd=qd, sledge_qdd=qdd)
        if self.stepper is None:
            # one model evaluation per sample (twin.sim.exponential), inputs held linearly
            self.stepper = ExponentialStepper(self.model, 1.0 / self.fs_hz, u0=U[0])
            Y0 = self.model.evaluate(self.stepper.x, U[0])[1][None, :]
            Y = np.vstack([Y0, self.stepper.run(U[1:])]) if n > 1 else Y0
        else:
            Y = self.stepper.run(U)
        if not np.isfinite(Y).all():  # never seen; a reset keeps the stream alive
            self.stepper = None
            self.health.resets += 1
            return None
        predicted = Y[:, L.Y_CABIN_F:L.Y_CABIN_F + 6]
        measured = rows[:, COLUMNS["cabin"]]
        self.health.samples += n
        return TwinOutput(self.aligner.time_ns(k0), self.dt_ns, predicted.copy(),
                          measured - predicted, measured, self.stepper.x.copy(), q[-1].copy(),
                          forces[-1].copy(), Y[-1, L.Y_STROKE:L.Y_STROKE + 2].copy(),
                          travel[-1].copy(), np.hstack([sledge, forces, travel]))
