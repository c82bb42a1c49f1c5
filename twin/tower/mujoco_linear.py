"""MuJoCo's own linearization of the MuJoCo plant: modes and frequency responses.

Central differences of one internal step (``mj_step``, as ``mujoco.mjd_transitionFD``
does) about the plant's static equilibrium give x_{k+1} = A x_k + B u_k and
y_k = C x_k + D u_k, with the state (qpos, qvel[, act]), the inputs the actuator
controls (f1, f2 in N) and the outputs the sensors (the IMUs' specific force and rate).
Nothing of the twin is used.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

# the closing condition's stabilization (constraint error dynamics at ~1 / (2 h), real or
# near it) against the car's own modes (below 100 Hz): a mode is the car's if it
# oscillates (zeta < ZETA_MAX) below F_MAX_HZ
F_MAX_HZ = 200.0
ZETA_MAX = 0.5


@dataclass
class DiscreteLinear:
    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    h_s: float  # the internal step the matrices are for
    sensors: dict  # sensor name -> slice of the outputs

    def modes(self) -> list[tuple[float, float]]:
        """(natural frequency Hz, damping ratio) of the car's modes, lowest first, from
        lambda = log(z) / h of the step map's eigenvalues z."""
        z = np.linalg.eigvals(self.A)
        z = z[np.abs(z) > 1e-12]
        lam = np.log(z.astype(complex)) / self.h_s
        out = []
        for s in lam[lam.imag > 0]:
            f, zeta = abs(s) / (2 * np.pi), -s.real / abs(s)
            if f < F_MAX_HZ and zeta < ZETA_MAX:
                out.append((float(f), float(zeta)))
        return sorted(out)

    def frf(self, f_hz, input_index: int, sensor: str) -> np.ndarray:
        """Frequency response from control ``input_index`` to ``sensor`` (complex,
        (len(f_hz), dim)). The state part is advanced by half a step: the held input of
        a step acts, on average, half a step late (the zero-order hold's delay), whereas
        the direct term D acts at once."""
        rows = self.sensors[sensor]
        C, Dm, b = self.C[rows], self.D[rows, input_index], self.B[:, input_index]
        n = self.A.shape[0]
        out = []
        for f in np.atleast_1d(f_hz):
            wh = 2 * np.pi * f * self.h_s
            z = np.exp(1j * wh)
            state = C @ np.linalg.solve(z * np.eye(n) - self.A, b)
            out.append(state * np.exp(0.5j * wh) / np.sinc(wh / (2 * np.pi)) + Dm)
        return np.array(out)


def linearize(plant, eps: float = 1e-6) -> DiscreteLinear:
    """Linearize a :class:`~twin.tower.mujoco_plant.MujocoPlant` about its equilibrium
    (it must be at rest there, as after construction; its state is restored).

    Central differences of one ``mj_step`` and of ``mj_forward``'s sensor readings, as
    ``mujoco.mjd_transitionFD`` does (which refuses the RK4 integrator)."""
    import mujoco
    m, d = plant.model, plant.data
    x0 = (d.qpos.copy(), d.qvel.copy(), d.act.copy())
    plant._set_inputs(np.zeros(2), 0.0, np.zeros(m.nv))
    nv, na, nu = m.nv, m.na, m.nu
    nx = 2 * nv + na

    def run(dx, du):
        d.qpos[:] = x0[0] + dx[:nv]
        d.qvel[:] = x0[1] + dx[nv:2 * nv]
        d.act[:] = x0[2] + dx[2 * nv:]
        d.ctrl[:] = du
        mujoco.mj_forward(m, d)
        y = d.sensordata.copy()
        mujoco.mj_step(m, d)
        return np.concatenate([d.qpos, d.qvel, d.act]), y

    A, C = np.zeros((nx, nx)), np.zeros((m.nsensordata, nx))
    B, D = np.zeros((nx, nu)), np.zeros((m.nsensordata, nu))
    for k in range(nx + nu):
        cols = []
        for sign in (1.0, -1.0):
            dx, du = np.zeros(nx), np.zeros(nu)
            step = eps if k < nx else 1.0  # 1 N of force
            (dx if k < nx else du)[k if k < nx else k - nx] = sign * step
            cols.append(run(dx, du))
        dxn = (cols[0][0] - cols[1][0]) / (2 * step)
        dy = (cols[0][1] - cols[1][1]) / (2 * step)
        if k < nx:
            A[:, k], C[:, k] = dxn, dy
        else:
            B[:, k - nx], D[:, k - nx] = dxn, dy
    d.qpos[:], d.qvel[:], d.act[:] = x0
    d.ctrl[:] = 0.0
    mujoco.mj_forward(m, d)
    sensors = {}
    for k in range(m.nsensor):
        name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_SENSOR, k)
        a = int(m.sensor_adr[k])
        sensors[name] = slice(a, a + int(m.sensor_dim[k]))
    return DiscreteLinear(A, B, C, D, float(m.opt.timestep), sensors)
