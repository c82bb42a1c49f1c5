"""Nonlinear and linear frequency responses agree at small amplitude (eq. 3 vs eq. 5).

The nonlinear 3-DOF twin (sledge at rest) is driven on f1 by a small sine and simulated
with the fixed-step stepper at 1 kHz until the free response has died out (damping
ratios about 0.05: 12 s is more than 12 decay times of the slowest mode). The response
of a_P0 is then estimated by orthogonal correlation over whole periods (as in the
paper's identification) and compared with the linearized model's frequency response.
"""

import numpy as np
import pytest

from twin.model import layout as L
from twin.sim.stepper import Stepper

DT = 1e-3
F_AMP = 5.0  # N: small, bearing angles ~1e-6 rad


def correlate(y, t, f):
    """Complex amplitude Y of y = Re(Y e^{i w t}) over the given (whole-period) window."""
    e = np.exp(-2j * np.pi * f * t)
    return 2.0 * (y * e[:, None]).mean(axis=0) if y.ndim == 2 else 2.0 * (y * e).mean()


def nonlinear_frf(model, f, actuator, settle_s=12.0, periods=None):
    periods = periods or int(np.ceil(2.0 * f))
    n_settle = int(round(settle_s / DT))
    n_meas = int(round(periods / f / DT))
    assert abs(n_meas * DT * f - round(n_meas * DT * f)) < 1e-9  # whole periods
    t = DT * np.arange(1, n_settle + n_meas + 1)
    forces = np.zeros((len(t), 2))
    forces[:, actuator] = F_AMP * np.sin(2 * np.pi * f * t)
    st = Stepper(model, DT)
    Y = st.run(model.input_sequence(len(t), f_N=forces))
    sl = slice(n_settle, None)
    Ya = correlate(Y[sl, L.Y_A_P0:L.Y_A_P0 + 3], t[sl], f)
    Fu = correlate(forces[sl, actuator], t[sl], f)
    return Ya / Fu


# whole periods at 1 kHz: f * periods * 1000 samples an integer
CASES = [(3.0, 6), (5.5, 11), (9.5, 19), (11.3, 113), (20.0, 40)]


@pytest.mark.parametrize("f,periods", CASES)
def test_nonlinear_matches_linear_frf(f, periods, twin_model, twin_linear):
    """|H_nl - H_lin| < 0.5 % of |H_lin| (vector norm over ax, ay, az), and per axis
    within 0.5 % of the largest axis, for f1 -> a_P0."""
    H_nl = nonlinear_frf(twin_model, f, 0, periods=periods)
    H_lin = twin_linear.frf([f], "f1", "P0")[0]
    err = np.abs(H_nl - H_lin)
    assert np.linalg.norm(err) < 5e-3 * np.linalg.norm(H_lin), (f, H_nl, H_lin)
    assert np.max(err) < 5e-3 * np.max(np.abs(H_lin)), (f, H_nl, H_lin)


def test_frf_comparison_can_fail(twin_model, twin_linear):
    """Negative control: the same estimate compared with the response at a neighbouring
    frequency near the 11.3 Hz mode (1 Hz off) is far outside 0.5 %."""
    H_nl = nonlinear_frf(twin_model, 11.3, 0, settle_s=6.0, periods=113)
    H_other = twin_linear.frf([12.3], "f1", "P0")[0]
    assert np.linalg.norm(H_nl - H_other) > 0.05 * np.linalg.norm(H_other)
