"""The sledge-motion estimator's compiled block pass against the chain it implements,
written out here with scipy.signal.lfilter over the whole series, np.cross and a
convolution: the same numbers for any split of a stream into blocks.

Also the estimator's physics on a motion known in closed form: a sledge rocking and
swaying sinusoidally, its IMU's readings derived by hand from the rigid-body relation.
"""

import numpy as np
import pytest
from scipy import signal

from twin import params as params_mod
from twin.model.layout import rpy_matrix
from twin.sim.sledge_motion import DIFF_TAPS, LOOKAHEAD, SledgeMotionEstimator

FS = 1000.0


@pytest.fixture(scope="module")
def params():
    return params_mod.load()


def reference(params, imu, travel_acc, ahead, n_first, f_hp=0.02, f_leak=1.0):
    """The estimate of the whole series ``imu`` at once, the high-passes started on the
    mean of its first ``n_first`` samples (as the estimator does on its first block)."""
    dt = 1 / FS
    R = rpy_matrix(params["imu.sledge.mount_rpy_rad"])
    r = np.asarray(params.points["Cs_to_Su"], float)
    hp = signal.butter(1, f_hp, "highpass", fs=FS)

    def leaky(f_hz):
        return [dt / 2, dt / 2], [1.0, -np.exp(-2 * np.pi * f_hz * dt)]

    def highpass(x):
        zi = signal.lfilter_zi(*hp)[:, None] * x[:n_first].mean(axis=0)
        return signal.lfilter(*hp, x, axis=0, zi=zi)[0]

    f = imu[:, :3] @ R.T
    w_raw = imu[:, 3:] @ R.T
    span = np.vstack([np.repeat(w_raw[:1], LOOKAHEAD, axis=0), w_raw, ahead[:, 3:] @ R.T])
    wd = np.column_stack([np.convolve(span[:, i], DIFF_TAPS[::-1], "valid")
                          for i in range(3)]) / dt
    w = highpass(w_raw)
    ang = signal.lfilter(*leaky(f_hp), w, axis=0)
    a_su = f + np.cross(ang, f)
    a_su[:, 2] -= params.g + travel_acc
    a_su = highpass(a_su)
    a_cs = a_su - np.cross(wd, r) - np.cross(w, np.cross(w, r))
    vel = signal.lfilter(*leaky(f_leak), a_cs, axis=0)
    pos = signal.lfilter(*leaky(f_leak), vel, axis=0)
    return np.hstack([pos, ang]), np.hstack([vel, w]), np.hstack([a_cs, wd])


def test_compiled_blocks_equal_the_whole_series_chain(params):
    rng = np.random.default_rng(7)
    n = 3000
    t = np.arange(n + LOOKAHEAD) / FS
    imu = np.column_stack([0.3 * np.sin(2 * np.pi * 3 * t), 0.2 * np.cos(2 * np.pi * 7 * t),
                           params.g + 0.1 * np.sin(2 * np.pi * 11 * t),
                           0.01 * np.sin(2 * np.pi * 5 * t), 0.02 * np.cos(2 * np.pi * 2 * t),
                           0.005 * np.sin(2 * np.pi * 13 * t)])
    imu += rng.normal(scale=1e-3, size=imu.shape) + [0.05, -0.02, 0.01, 1e-3, -2e-3, 5e-4]
    travel_acc = 0.4 * np.sin(2 * np.pi * 0.3 * t)
    # blocks of any length, one shorter than the look-ahead among them
    cuts = np.cumsum(rng.integers(1, 25, size=400))
    cuts = np.concatenate([[0], [10, 12], cuts[cuts > 12]])
    cuts = cuts[cuts < n].tolist() + [n]
    est = SledgeMotionEstimator(params, FS)
    parts = [est.estimate(imu[a:b], travel_acc[a:b], imu[b:b + LOOKAHEAD])
             for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    got = [np.vstack([p[i] for p in parts]) for i in range(3)]
    want = reference(params, imu[:n], travel_acc[:n], imu[n:], n_first=cuts[1])
    for g, w, name in zip(got, want, ("q", "qd", "qdd"), strict=True):
        scale = np.abs(w).max(axis=0) + 1e-30
        np.testing.assert_allclose(g / scale, w / scale, atol=1e-11, err_msg=name)


def test_rocking_sledge_is_recovered_from_its_imu(params):
    """A sledge that rolls (alpha) at 4 Hz about C_s, held level otherwise: its IMU at S_u
    reads the rate alpha' about x and the specific force of S_u, a_S - g in body axes,
    with a_S = w' x r + w x (w x r). The estimate must give back alpha, alpha' and alpha''
    and a C_s at rest."""
    dt = 1 / FS
    amp, f_hz = 2e-4, 4.0
    om = 2 * np.pi * f_hz
    t = np.arange(int(6 * FS) + LOOKAHEAD) * dt
    # from rest: an envelope rising over the first second (an IMU cannot tell a rate it
    # starts on from a bias)
    on = t < 1.0
    env = np.where(on, 0.5 * (1 - np.cos(np.pi * t)), 1.0)
    env_d = np.where(on, 0.5 * np.pi * np.sin(np.pi * t), 0.0)
    env_dd = np.where(on, 0.5 * np.pi ** 2 * np.cos(np.pi * t), 0.0)
    sin, cos = np.sin(om * t), np.cos(om * t)
    alpha = amp * env * sin
    alpha_d = amp * (env_d * sin + env * om * cos)
    alpha_dd = amp * (env_dd * sin + 2 * env_d * om * cos - env * om ** 2 * sin)
    r = np.asarray(params.points["Cs_to_Su"], float)
    w = np.column_stack([alpha_d, 0 * t, 0 * t])
    wd = np.column_stack([alpha_dd, 0 * t, 0 * t])
    a_s = np.cross(wd, r) + np.cross(w, np.cross(w, r))
    grav = np.column_stack([0 * t, 0 * t, np.full_like(t, params.g)])
    # specific force in sledge axes: R(alpha)^T (a_S + g e_z), small angle
    spec = a_s + grav
    spec_body = spec - np.cross(np.column_stack([alpha, 0 * t, 0 * t]), spec)
    R_mount = rpy_matrix(params["imu.sledge.mount_rpy_rad"])
    imu = np.hstack([spec_body @ R_mount, w @ R_mount])
    n = len(t) - LOOKAHEAD
    est = SledgeMotionEstimator(params, FS)
    out = [est.estimate(imu[a:a + 10], np.zeros(10), imu[a + 10:a + 10 + LOOKAHEAD])
           for a in range(0, n, 10)]
    q, qd, qdd = (np.vstack([o[i] for o in out]) for i in range(3))
    late = slice(int(4 * FS), n)
    # the angle carries the high-pass's start-up transient (time constant 8 s) and both
    # leaks' phase (0.5 % each at 4 Hz): measured 2.2 %; the rate 0.5 %; the
    # differentiated acceleration 1e-7
    for got, want, bound in ((q[late, 3], alpha[late], 0.03),
                             (qd[late, 3], alpha_d[late], 0.01),
                             (qdd[late, 3], alpha_dd[late], 1e-5)):
        err = np.sqrt(np.mean((got - want) ** 2)) / np.sqrt(np.mean(want ** 2))
        assert err < bound, err
    # C_s stays at rest: its estimated acceleration is small beside S_u's
    assert np.abs(qdd[late, :3]).max() < 0.02 * np.abs(a_s[late]).max() + 1e-6
