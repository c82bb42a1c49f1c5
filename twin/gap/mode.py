"""``structural_mode``: an elastic mode the cabin IMU sees (cabin plate, cabin on its
passive dampers, frame fork), as a body that moves and pushes back.

A modal mass m sits at the cabin IMU on a spring and damper along a unit direction d
(IMU axes), k = m w^2, c = 2 zeta m w. Its motion z relative to the frame obeys
z'' + 2 zeta w z' + w^2 z = -d . f, f the specific force of the frame at the IMU (the
twin's cabin accelerometer, eq. 4), and it pushes the frame with k z + c z' along d.
The twin holds that mass rigidly in m_bc, so the change to the twin is the force
-m z'' d at the IMU: the generalized torque tau = -m J^T d z'' on the Cardan angles,
J the IMU point's Jacobian. The IMU reads the frame's motion plus ``gain`` d z''
(the share of the mode's own motion where it sits).

The loop is closed on the linear twin (eq. 5): with J = D_tau M (D_tau the cabin
accelerometer's direct response to a torque, M^-1 = dq''/dtau) the mode and the car's
change form one 8-state system driven by the twin's own d . f. A mass of zero leaves
the base-excited oscillator of a reading alone, which the first stage fits on P0's
acceleration (a grid over the frequency for each of a few damping ratios, each
best refined by least squares, the best kept) to start the second.
Parameters: f, zeta, gain, the modal mass and d (two angles).
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from twin.gap.candidate import Candidate, Fit, lsq
from twin.gap.linear_twin import lti_run
from twin.gap.problem import Problem
from twin.sim.exponential import discretize

ACCEL = slice(0, 3)


def _filtered(base: np.ndarray, f_hz: float, zeta: float, fs: float) -> np.ndarray:
    """The relative acceleration of a base-excited oscillator: -s^2 / (s^2 + 2 zeta w s
    + w^2) of ``base`` (bilinear)."""
    w = 2 * np.pi * f_hz
    b, a = signal.bilinear([-1.0, 0.0, 0.0], [1.0, 2 * zeta * w, w * w], fs=fs)
    return signal.lfilter(b, a, base, axis=0)


def _project(target: np.ndarray, h: np.ndarray) -> tuple[float, np.ndarray]:
    """The best rank-one g d d^T mapping the filtered base ``h`` (rows, 3) to the
    accelerometer ``target``: (g, d)."""
    M, *_ = np.linalg.lstsq(h, target, rcond=None)  # target ~ h M
    lam, vec = np.linalg.eigh(0.5 * (M + M.T))
    k = int(np.argmax(np.abs(lam)))
    d = vec[:, k] * (1 if vec[np.argmax(np.abs(vec[:, k])), k] > 0 else -1)
    return float(d @ M @ d), d


def _normals(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors normal to ``d`` and to each other."""
    e1 = np.cross(d, np.eye(3)[int(np.argmin(np.abs(d)))])
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(d, e1)


def coupled_run(prob: Problem, f_hz: float, zeta: float, mass_kg: float,
                d: np.ndarray, drive: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The car's band-passed change (n, 6) and the mode's relative acceleration z''
    (n,) for a mode of ``mass_kg`` driven by ``drive`` = d . f (band-passed), on the
    cabin IMU's linear twin (the module docstring)."""
    lin = prob.lin_cabin
    w = 2 * np.pi * f_hz
    J = lin.D_tau[ACCEL] @ np.linalg.inv(lin.B_tau[3:6])
    b = -mass_kg * (J.T @ d)  # tau per unit z''
    Cf = lin.C[ACCEL]
    kappa = 1.0 + float(d @ lin.D_tau[ACCEL] @ b)
    a_x = -(d @ Cf) / kappa
    a_z = np.array([-w * w, -2 * zeta * w]) / kappa
    a_s = -1.0 / kappa
    nx = lin.A.shape[0]
    A = np.zeros((nx + 2, nx + 2))
    A[:nx, :nx] = lin.A + np.outer(lin.B_tau @ b, a_x)
    A[:nx, nx:] = np.outer(lin.B_tau @ b, a_z)
    A[nx, nx + 1] = 1.0
    A[nx + 1, :nx], A[nx + 1, nx:] = a_x, a_z
    B = np.zeros((nx + 2, 1))
    B[:nx, 0] = lin.B_tau @ b * a_s
    B[nx + 1, 0] = a_s
    ny = lin.C.shape[0]
    C = np.zeros((ny + 1, nx + 2))
    C[:ny, :nx] = lin.C + np.outer(lin.D_tau @ b, a_x)
    C[:ny, nx:] = np.outer(lin.D_tau @ b, a_z)
    C[ny, :nx], C[ny, nx:] = a_x, a_z
    D = np.zeros((ny + 1, 1))
    D[:ny, 0] = lin.D_tau @ b * a_s
    D[ny, 0] = a_s
    Phi, G0, G1, _ = discretize(A, B, lin.dt_s)
    u = np.ascontiguousarray(drive[:, None])
    Y = np.empty((len(u), ny + 1))
    X = np.empty((len(u), nx + 2))
    lti_run(Phi, G0, G1, np.ascontiguousarray(C), np.ascontiguousarray(D), u, Y, X)
    return Y[:, :6], Y[:, ny]


class StructuralMode(Candidate):
    """A structural mode with its modal mass (the module docstring)."""

    name = "structural_mode"
    n_params = 6

    def _base(self, prob: Problem) -> np.ndarray:
        """P0's acceleration as the first stage's mode feels it: the twin's, with the
        change the other effects found make to it."""
        a = prob.a_p0
        return prob.bandpass(a - np.median(a, axis=0)) + prob.accel_shift

    def _specific_force(self, prob: Problem) -> np.ndarray:
        """The frame's specific force at the IMU (band-passed linear twin, with the
        found effects' change): what drives the second stage's mode."""
        cache = prob.__dict__.setdefault("_mode_f", {})
        if "f" not in cache:
            cache["f"] = prob.bandpass(prob.base.Y[:, ACCEL])
        return cache["f"] + prob.pred_shift[:, ACCEL]

    def _open_cost(self, prob, rows, base, f, zeta):
        h = _filtered(base, f, zeta, prob.fs_hz)
        g, d = _project(prob.target[rows, ACCEL], h[rows])
        if not prob.pointwise_sense:
            return prob.weighted_residual(self._reading(h @ d, g, d), rows)
        dy = g * self._reading_at(h[rows] @ d, d)
        return ((prob.target[rows] - prob.sensed(dy)) * np.sqrt(prob.weights)).ravel()

    @staticmethod
    def _reading_at(zdd: np.ndarray, d: np.ndarray) -> np.ndarray:
        """(len(zdd), 6) the IMU's reading of a unit-gain mode: z'' along d on the
        accelerometers."""
        dy = np.zeros((len(zdd), 6))
        dy[:, ACCEL] = zdd[:, None] * d[None, :]
        return dy

    def _reading(self, zdd, g, d, car=None):
        dy = g * self._reading_at(zdd, d)
        return dy if car is None else car + dy

    def _coupled(self, prob, rows, sf, f, zeta, m, d, full=False):
        """A coupled mode with its gain projected: the weighted residual at ``rows``
        and the gain, or (``full``) the change on every sample and the gain."""
        car, zdd = coupled_run(prob, f, zeta, m, d, sf @ d)
        if not prob.pointwise_sense or full:
            # a late IMU reads the change through a filter: every sample is needed
            reg = self._reading(zdd, 1.0, d)
            r0 = prob.weighted_residual(car, rows)
            x = prob.weighted_residual(None, rows, target=prob.sensed(reg))
            g = float(x @ r0 / (x @ x)) if x @ x > 0 else 0.0
            dy = self._reading(zdd, g, d, car)
            return (dy if full else prob.weighted_residual(dy, rows)), g
        w = np.sqrt(prob.weights)
        r0 = (prob.target[rows] - prob.sensed(car[rows])) * w
        x = prob.sensed(self._reading_at(zdd[rows], d)) * w
        g = float(np.sum(x * r0) / np.sum(x * x)) if np.any(x) else 0.0
        return (r0 - g * x).ravel(), g

    def fit(self, prob, mask):
        cfg = prob.settings["fit"]
        rows = prob.rows(mask)
        base = self._base(prob)
        lo, hi = cfg["mode_f_lo_hz"], cfg["mode_f_hi_hz"]
        grid = np.exp(np.arange(np.log(lo), np.log(hi), np.log1p(cfg["mode_grid_step"])))
        # a light mode between grid lines only shows to a broader one, and a start at a
        # broad one can stall there: the best frequency of each of the grid's damping
        # ratios is refined, the best refined kept
        def open_cost(v):
            return self._open_cost(prob, rows, base, np.exp(v[0]), np.exp(v[1]))

        def sse(v):
            return float(np.sum(open_cost(v) ** 2))

        starts = [min(grid, key=lambda f: sse(np.log([f, z]))) for z in cfg["mode_grid_zetas"]]
        refined = [lsq(open_cost, np.log([f, z]),
                       bounds=(np.log([lo / 1.1, 1e-3]), np.log([hi * 1.1, 0.7])),
                       max_nfev=cfg["mode_refine_nfev"])
                   for f, z in zip(starts, cfg["mode_grid_zetas"], strict=True)]
        x = min(refined, key=sse)
        f, zeta = float(np.exp(x[0])), float(np.exp(x[1]))
        h = _filtered(base, f, zeta, prob.fs_hz)
        _, d = _project(prob.target[rows, ACCEL], h[rows])
        sf = self._specific_force(prob)
        m_max = cfg["mode_mass_max_kg"]

        e1, e2 = _normals(d)

        def direction(v):
            u = d + v[3] * e1 + v[4] * e2
            return u / np.linalg.norm(u)

        def cost(v):
            return self._coupled(prob, rows, sf, np.exp(v[0]), np.exp(v[1]), v[2],
                                 direction(v))[0]

        x = lsq(cost, [np.log(f), np.log(zeta), 0.1 * m_max, 0.0, 0.0],
                bounds=([np.log(lo / 1.1), np.log(1e-3), 0.0, -1.0, -1.0],
                        [np.log(hi * 1.1), np.log(0.7), m_max, 1.0, 1.0]),
                x_scale=[0.01, 0.1, 0.1 * m_max, 0.01, 0.01], max_nfev=cfg["mode_refine_nfev"])
        f, zeta, m, d = float(np.exp(x[0])), float(np.exp(x[1])), float(x[2]), direction(x)
        dy, g = self._coupled(prob, rows, sf, f, zeta, m, d, full=True)
        params = {"f_hz": f, "zeta": zeta, "gain": g, "mass_kg": m, "direction": d.tolist()}
        return Fit(self.name, params, self.n_params, dy)

    def redo(self, prob, params):
        d = np.asarray(params["direction"])
        car, zdd = coupled_run(prob, params["f_hz"], params["zeta"], params["mass_kg"], d,
                               self._specific_force(prob) @ d)
        return self._reading(zdd, params["gain"], d, car)

    def signature(self, prob, fit):
        p = fit.params
        d = ", ".join(f"{v:.2f}" for v in p["direction"])
        return [f"a mode at {p['f_hz']:.2f} Hz, zeta {p['zeta']:.3f}, modal mass "
                f"{p['mass_kg']:.1f} kg, gain {p['gain']:.3f} along ({d}) in the cabin "
                "IMU's axes"]
