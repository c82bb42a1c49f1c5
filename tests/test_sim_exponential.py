"""The exponential integrator: as accurate as asked, and a stepper like the others."""

import numpy as np
import pytest

from twin.errors import InputError
from twin.sim.batch import simulate_adaptive
from twin.sim.bench import bench_inputs
from twin.sim.exponential import ExponentialStepper, discretize


@pytest.mark.slow
def test_matches_the_adaptive_reference(twin_model):
    """400 N at 9.5 Hz on f1 and a swaying sledge: within 1e-4 of a tight adaptive
    integration (measured: 1.2e-5; it holds the sledge motion linearly, the reference
    by the quintic, and the difference is inside that)."""
    t, U = bench_inputs(twin_model, 2.0, 1000.0)
    x0 = twin_model.equilibrium(U[0])
    _, Yref = simulate_adaptive(twin_model, t, U, x0)
    Y = ExponentialStepper(twin_model, 1e-3, x0=x0, u0=U[0]).run(U[1:])
    err = np.max(np.abs(Y[:, 0:3] - Yref[:, 0:3])) / np.max(np.abs(Yref[:, 0:3]))
    assert err < 1e-4


def test_discretization_of_a_known_system():
    """x' = -x + u with u ramping from 0 to 1 over h: x(h) = h - 1 + e^-h from rest."""
    h = 0.1
    Phi, G0, G1, Gr = discretize(np.array([[-1.0]]), np.array([[1.0]]), h)
    assert Phi[0, 0] == pytest.approx(np.exp(-h), rel=1e-12)
    assert G0[0, 0] == pytest.approx(1 - np.exp(-h), rel=1e-12)
    assert G1[0, 0] == pytest.approx((h - 1 + np.exp(-h)) / h, rel=1e-10)
    assert Gr[0, 0] == pytest.approx(1 - np.exp(-h), rel=1e-12)


def test_blocks_equal_steps_and_state_restores(twin_model):
    t, U = bench_inputs(twin_model, 0.2, 1000.0)
    a = ExponentialStepper(twin_model, 1e-3, u0=U[0])
    b = ExponentialStepper(twin_model, 1e-3, u0=U[0])
    Ya = a.run(U[1:])
    Yb = np.array([b.step(u) for u in U[1:]])
    assert np.array_equal(Ya, Yb)
    saved = a.save()
    Y1 = a.run(U[1:51])
    a.restore(saved)
    assert np.array_equal(a.run(U[1:51]), Y1)


def test_free_variant_is_refused(free_model):
    with pytest.raises(InputError, match="3-DOF"):
        ExponentialStepper(free_model, 1e-3)
