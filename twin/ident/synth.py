"""Stepped-sine recordings made by the model itself, for tests and the benchmark.

The 3-DOF twin (sledge at rest) is driven by the plan with :class:`~twin.sim.stepper.Stepper`
(with a correction of its linear input hold, see :func:`simulate`); the cabin IMU reading
(specific force, sensor axes) and the forces go into CSV interchange columns. Noise is
added afterwards and separately (:func:`add_noise`): it is additive, so one noise-free
simulation serves many seeded noise realisations. The default level
(``config/ident.toml`` [noise]) is 0.01 m/s^2 RMS white at 1 kHz on each IMU axis, a MEMS
accelerometer of about 45 ug/sqrt(Hz) over the 500 Hz band, and 0.5 N RMS on the
measured forces.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np

from twin import params as params_mod
from twin.errors import InputError
from twin.ident.plan import Plan
from twin.model import layout as L
from twin.model.car import CarModel
from twin.sim.stepper import Stepper

IMU_COLUMNS = ("cabin_ax", "cabin_ay", "cabin_az")


def simulate(plan: Plan, params: params_mod.Params | None = None, actuators=(1, 2),
             fs_hz: float = 1000.0, oversample: int = 1,
             hold_correction: bool = True) -> dict[str, np.ndarray]:
    """Play ``plan`` on each actuator in turn (the other at zero); noise-free columns.

    The stepper holds its input samples linearly between samples, so the plant does not
    feel the plan's continuous sine but its linear interpolant, whose fundamental is
    smaller by sinc^2(f / fs) (0.3 % at 30 Hz and 1 kHz); yet the cabin IMU's reading at a
    sample has a direct force term (the acceleration from the force *at* the sample),
    which sees the sample itself. Raising the fed force by 1 / sinc^2 alone (as done
    before) makes the motion right but that direct term too large (+0.3 % at 30 Hz);
    leaving it out makes the motion too small, which the reading amplifies by
    (f_mode / f)^2 below the modes, about (w_mode h)^2 / 12 = 3e-4 of |G| at every
    frequency. Both are far above the noise's standard error of a good point. With
    ``hold_correction`` the force fed to the plant is raised by 1 / sinc^2 (the motion
    then follows the true force's fundamental) and the direct term of the reading is
    brought back to the true force sample (the reading is linear in the force at a given
    state; the term is taken at the equilibrium): what is left is < 1e-5 of |G|.
    ``oversample`` n > 1 integrates n times finer and keeps every n-th sample (the
    uncorrected mismatch falls as 1 / n^2). Each actuator's part starts from the static
    equilibrium; the parts run in parallel threads (the compiled integrator releases
    the GIL).

    Returns
    -------
    dict
        Interchange columns ``t``, ``f1``, ``f2``, ``cabin_ax``, ``cabin_ay``, ``cabin_az``
        at ``fs_hz``.
    """
    if not actuators or any(a not in (1, 2) for a in actuators):
        raise InputError(f"synth: actuators must be 1 and/or 2, got {actuators!r}")
    if int(oversample) != oversample or oversample < 1:
        raise InputError(f"synth: oversample must be a positive integer, got {oversample!r}")
    oversample = int(oversample)
    _, force, index = plan.to_signal(fs_hz, oversample)
    n = len(force)
    gain = np.ones_like(force)
    if hold_correction:
        on = index >= 0
        gain[on] = 1.0 / np.sinc(plan.f_hz[index[on]] / (fs_hz * oversample)) ** 2
    imu = slice(L.Y_CABIN_F, L.Y_CABIN_F + 3)

    def part(a: int) -> np.ndarray:
        model = CarModel(params, "twin")
        f = np.zeros((n, 2))
        f[:, a - 1] = force * gain
        U = model.input_sequence(n, f_N=f)
        x0 = model.equilibrium()
        st = Stepper(model, 1.0 / (fs_hz * oversample), x0=x0, u0=U[0])
        Y = np.empty((n, L.N_Y))
        Y[0] = model.evaluate(st.x, U[0])[1]
        Y[1:] = st.run(U[1:])
        Y = Y[::oversample, imu]
        if hold_correction:
            # the reading's direct force term (qdd from the force at the sample) back to
            # the true force sample; it is linear in the force at a given state
            unit = np.zeros((2, 2))
            unit[1, a - 1] = 1.0
            U2 = model.input_sequence(2, f_N=unit)
            y0, y1 = (model.evaluate(x0, u)[1][imu] for u in U2)
            Y -= np.outer((gain[::oversample] - 1) * force[::oversample], y1 - y0)
        return Y

    if len(actuators) > 1:
        with ThreadPoolExecutor(max_workers=len(actuators)) as pool:
            parts = list(pool.map(part, actuators))
    else:
        parts = [part(actuators[0])]
    f_out = force[::oversample]
    m = len(f_out)
    f = np.zeros((m * len(actuators), 2))
    for k, a in enumerate(actuators):
        f[k * m:(k + 1) * m, a - 1] = f_out
    Y = np.concatenate(parts)
    cols = {"t": np.arange(len(f)) / fs_hz, "f1": f[:, 0], "f2": f[:, 1]}
    for k, c in enumerate(IMU_COLUMNS):
        cols[c] = Y[:, k].copy()
    return cols


def add_noise(columns: dict, imu_rms_mps2: float, force_rms_N: float,
              seed: int | None = 0) -> dict[str, np.ndarray]:
    """A copy of ``columns`` with white Gaussian noise on the IMU axes and the forces."""
    rng = np.random.default_rng(seed)
    out = dict(columns)
    for c in IMU_COLUMNS:
        out[c] = columns[c] + imu_rms_mps2 * rng.standard_normal(len(columns[c]))
    for c in ("f1", "f2"):
        out[c] = columns[c] + force_rms_N * rng.standard_normal(len(columns[c]))
    return out
