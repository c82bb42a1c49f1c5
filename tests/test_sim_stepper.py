"""The fixed-step stepper: accuracy against a tight adaptive reference, and streaming.

The stepper (RK4 at 1 kHz over sampled inputs) must reproduce the adaptive DOP853
solution of the same continuous input (rtol 1e-10) to 1e-4 relative in the P0
acceleration (max abs error / max abs value), for the twin driven by actuator forces and
a prescribed sledge motion, and for the free sledge driven by forces and rail offsets.
Feeding the samples one at a time, in blocks, or across a save/restore must not change
a bit of the result: a twin that follows a stream is deterministic.
"""

import numpy as np
import pytest

from twin.errors import InputError
from twin.model import layout as L
from twin.sim.batch import simulate_adaptive
from twin.sim.stepper import Stepper, StepperState

DT = 1e-3


def sledge_motion(t):
    """Smooth sledge pose with exact rates and accelerations (m, rad)."""
    w = 2 * np.pi * np.array([2.0, 3.3, 1.1, 4.1, 2.7, 3.7])
    A = np.array([1e-3, 1.5e-3, 2e-3, 1e-3, 5e-4, 1e-3])
    ph = np.array([0.0, 0.4, 0.8, 1.2, 1.6, 2.0])
    arg = np.outer(t, w) + ph
    return A * np.sin(arg), A * w * np.cos(arg), -A * w**2 * np.sin(arg)


def forces(t):
    return np.column_stack([300 * np.sin(2 * np.pi * 9.5 * t),
                            200 * np.sin(2 * np.pi * 5.5 * t + 1.0)])


def twin_inputs(model, t):
    q, qd, qdd = sledge_motion(t)
    return model.input_sequence(len(t), f_N=forces(t), sledge_q=q, sledge_qd=qd,
                                sledge_qdd=qdd,
                                travel_acc_m_s2=0.3 * np.sin(2 * np.pi * 0.5 * t))


def free_inputs(model, t):
    w = 2 * np.pi * np.array([3.0, 4.0, 5.0, 6.0, 7.0, 8.0])
    rail = 2e-4 * np.sin(np.outer(t, w))
    rail_d = 2e-4 * w * np.cos(np.outer(t, w))
    return model.input_sequence(len(t), f_N=forces(t), rail_m=rail, rail_rate_m_s=rail_d)


def relative_error(model, U, T):
    t = DT * np.arange(len(U))
    x0 = model.equilibrium(U[0])
    st = Stepper(model, DT, x0=x0, u0=U[0])
    Y = st.run(U[1:])
    _, Y_ref = simulate_adaptive(model, t, U, x0, rtol=1e-10, atol=1e-13)
    a, a_ref = Y[:, L.Y_A_P0:L.Y_A_P0 + 3], Y_ref[:, L.Y_A_P0:L.Y_A_P0 + 3]
    return np.max(np.abs(a - a_ref)) / np.max(np.abs(a_ref)), np.max(np.abs(a_ref))


@pytest.mark.slow
def test_stepper_matches_adaptive_twin(twin_model):
    """Twin (3 DOF), forces + sledge motion + travel acceleration, 0.8 s: < 1e-4."""
    t = DT * np.arange(801)
    err, scale = relative_error(twin_model, twin_inputs(twin_model, t), t[-1])
    assert scale > 0.5  # m/s^2: the excitation is not negligible
    assert err < 1e-4, err


def test_stepper_matches_adaptive_free(free_model):
    """Free sledge (9 DOF), forces + rail unevenness, 0.5 s: < 1e-4."""
    t = DT * np.arange(501)
    err, scale = relative_error(free_model, free_inputs(free_model, t), t[-1])
    assert scale > 0.5
    assert err < 1e-4, err


def test_stepper_error_visible_at_coarse_step(twin_model):
    """Negative control: at 100 Hz sampling (step 10 ms, the 11.6 Hz modes barely
    resolved) the same comparison fails the 1e-4 bound."""
    h = 1e-2
    t = h * np.arange(41)
    U = twin_inputs(twin_model, t)
    x0 = twin_model.equilibrium(U[0])
    Y = Stepper(twin_model, h, x0=x0, u0=U[0]).run(U[1:])
    _, Y_ref = simulate_adaptive(twin_model, t, U, x0, rtol=1e-10, atol=1e-13)
    a, a_ref = Y[:, :3], Y_ref[:, :3]
    assert np.max(np.abs(a - a_ref)) / np.max(np.abs(a_ref)) > 1e-4


@pytest.mark.parametrize("variant", ["twin", "free"])
def test_save_restore_bit_identical(variant, twin_model, free_model):
    """Run 1 s, save, run 1 s; restore, run the same 1 s again: identical outputs,
    also through the dict form a restarted twin would read back."""
    model = twin_model if variant == "twin" else free_model
    t = DT * np.arange(1, 2001)
    U = twin_inputs(model, t) if variant == "twin" else free_inputs(model, t)
    st = Stepper(model, DT)
    st.run(U[:1000])
    saved = st.save()
    first = st.run(U[1000:])
    x_end, t_end = st.x.copy(), st.t_s
    st.restore(saved)
    again = st.run(U[1000:])
    assert np.array_equal(first, again)
    assert np.array_equal(st.x, x_end) and st.t_s == t_end
    st2 = Stepper(model, DT)
    st2.restore(StepperState.from_dict(saved.to_dict()))
    assert np.array_equal(st2.run(U[1000:]), first)
    assert np.abs(first[:, :3]).max() > 0.1


def test_block_run_equals_repeated_step(twin_model):
    """A block of samples gives bit for bit the outputs and state of the samples fed one
    by one."""
    t = DT * np.arange(1, 301)
    U = twin_inputs(twin_model, t)
    a, b = Stepper(twin_model, DT), Stepper(twin_model, DT)
    Yb = a.run(U)
    Ys = np.array([b.step(u) for u in U])
    assert np.array_equal(Yb, Ys)
    assert np.array_equal(a.x, b.x)
    assert np.abs(Yb[:, :3]).max() > 0.1


def test_stepper_rejects_bad_inputs(twin_model):
    """Wrong shapes and step sizes are input errors, not crashes."""
    with pytest.raises(InputError):
        Stepper(twin_model, 0.0)
    with pytest.raises(InputError):
        Stepper(twin_model, DT, x0=np.zeros(18))
    with pytest.raises(InputError):
        Stepper(twin_model, DT).run(np.zeros((3, L.N_U + 1)))
