"""The fit's model of a free sledge: the bearing's response with the sledge's measured
motion as a base excitation must be the free 9-DOF model's own response, exactly up to
linearization, when that motion is the free model's. A free sledge sits pitched on its
guide rollers under the car's weight (~2.6e-4 rad); the response model linearized with
the sledge at the zero pose was 1e-4 to 1e-3 of |G| off near the modes, which on
MuJoCo-plant recordings left c_alpha 0.02 % low and c_gamma 0.01 to 0.03 % high (2 to
4.5 standard errors)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy import linalg

from twin import params as params_mod
from twin.ident.response_model import ResponseModel
from twin.model.car import CarModel
from twin.model.linear import OUTPUT_ROWS, linearize


def _state_space_frf(lin, rows: slice, f_hz, j: int = 0) -> np.ndarray:
    nx = lin.A_ss.shape[0]
    out = []
    for f in f_hz:
        s = 2j * np.pi * f
        out.append(lin.C_ss[rows] @ linalg.solve(s * np.eye(nx) - lin.A_ss, lin.B_ss[:, j])
                   + lin.D_ss[rows, j])
    return np.array(out)


@pytest.fixture(scope="module")
def free_case():
    params = params_mod.load()
    lin = linearize(CarModel(params, "free"))
    f_hz = np.arange(3.0, 16.01, 0.5)
    first, size, _ = OUTPUT_ROWS["cabin_imu6"]
    cabin = _state_space_frf(lin, slice(first, first + 3), f_hz)
    first, size, _ = OUTPUT_ROWS["sledge_imu6"]
    sledge = _state_space_frf(lin, slice(first, first + size), f_hz)
    r = SimpleNamespace(actuator=1, f_hz=f_hz, idle=None, sledge_imu=sledge)
    return params, r, cabin


def _mismatch(params, r, cabin, sledge_free: bool) -> float:
    m = ResponseModel(params, sledge_free=sledge_free)
    u, e = m.drive(r)
    y = m.predict(m.c0, m.d0, r.f_hz, u, e)
    return float(np.max(np.abs(y - cabin) / np.abs(cabin).max(axis=0)))


def test_free_sledge_response_is_the_free_models(free_case):
    params, r, cabin = free_case
    err = _mismatch(params, r, cabin, sledge_free=True)
    zero_pose = _mismatch(params, r, cabin, sledge_free=False)
    print(f"\nmismatch of |G|: at the static pose {err:.2e}, at the zero pose {zero_pose:.2e}")
    assert err < 1e-6
    assert zero_pose > 5 * err  # the check can tell the pose
