"""Energy of the free-sledge model: conserved without damping, lost with it.

With all dampers zero (bearing, guide rollers, propulsion), no actuator force and no
travel acceleration, the 9-DOF model is conservative: gravity, the bearing's torsional
springs, the guide-roller springs and the propulsion's hold in z are all potential
forces, the closing condition is ideal (workless), and the gyroscopic terms do no work.
So E_kin + E_pot must stay constant along the motion. The drift is normalised by the
oscillation energy E(0) - E_eq (total energy minus that of the static equilibrium), since
the absolute potential energy depends on the arbitrary datum.
"""

import numpy as np
import pytest

from twin.model import layout as L
from twin.model.car import CarModel
from twin.sim.batch import simulate_adaptive

NO_DAMPING = {"bearing.d_Nms_per_rad": [0.0, 0.0, 0.0], "guide.d_Ns_per_m": 0.0,
              "propulsion.d_z_Ns_per_m": 0.0}


def energy(model, x):
    _, y = model.evaluate(x)
    return y[L.Y_E_KIN] + y[L.Y_E_POT]


def perturbed(model):
    x_eq = model.equilibrium()
    x0 = x_eq.copy()
    x0[:9] += [1e-4, -5e-5, 2e-4, 1e-4, -2e-4, 1e-4, 2e-3, -1e-3, 2e-3]
    x0[9:] += [1e-3, 0.0, -2e-3, 0.0, 1e-3, 0.0, 0.02, 0.01, -0.01]
    return x_eq, x0


def run(model, x0, T, n=51):
    t = np.linspace(0.0, T, n)
    X, Y = simulate_adaptive(model, t, model.input_sequence(n), x0, rtol=1e-10, atol=1e-13)
    return Y[:, L.Y_E_KIN] + Y[:, L.Y_E_POT]


@pytest.mark.slow
def test_energy_conserved_without_damping(params):
    """Undamped free sledge over 10 s: |E(t) - E(0)| / (E(0) - E_eq) < 1e-6."""
    model = CarModel(params.replace(**NO_DAMPING), variant="free")
    x_eq, x0 = perturbed(model)
    E_eq, E0 = energy(model, x_eq), energy(model, x0)
    assert E0 - E_eq > 0.1  # a real oscillation (joules)
    E = run(model, x0, 10.0)
    drift = np.max(np.abs(E - E0)) / (E0 - E_eq)
    assert drift < 1e-6, f"relative energy drift {drift:.3g}"


def test_equilibrium_is_energy_minimum(params):
    """At the static equilibrium the potential energy is stationary and minimal: small
    displacements raise it (to second order)."""
    model = CarModel(params.replace(**NO_DAMPING), variant="free")
    x_eq = model.equilibrium()
    E_eq = energy(model, x_eq)
    rng = np.random.default_rng(3)
    for _ in range(10):
        dx = np.zeros(model.nx)
        dx[:9] = rng.normal(0, 1, 9) * np.r_[np.full(6, 1e-5), np.full(3, 1e-4)]
        assert energy(model, x_eq + dx) > E_eq


def test_energy_decreases_with_damping(free_model):
    """Negative control: with the configured dampers the same motion loses a sizeable
    part of its oscillation energy within 1 s, and never gains energy."""
    x_eq, x0 = perturbed(free_model)
    E_eq, E0 = energy(free_model, x_eq), energy(free_model, x0)
    E = run(free_model, x0, 1.0, n=21)
    assert (E[-1] - E_eq) < 0.5 * (E0 - E_eq)
    assert np.all(np.diff(E) < 1e-9 * (E0 - E_eq))
