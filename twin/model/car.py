"""The nonlinear car model (eq. 3, 4) as a Python object: variants, inputs, equilibrium.

Two variants share one compiled right-hand side (:mod:`twin.model.multibody`):

``"twin"``
    3 DOF (alpha_b, beta_b, gamma_b). The sledge's pose, velocity and acceleration are
    inputs, as measured on the tower (section 3.1: "the motion of the sledge will be
    completely determined of the measured motion of the real sledge").
``"free"``
    9 DOF (x_s .. gamma_s, alpha_b, beta_b, gamma_b). The sledge rides on its guide
    rollers, rail unevenness enters there: the tower emulator's plant.

The state is ``x = [q, q']``. Inputs are one flat vector per sample (layout
:mod:`twin.model.layout`); build it with :meth:`CarModel.inputs`.
"""

from __future__ import annotations

import numpy as np
from scipy import optimize

from twin import params as params_mod
from twin.errors import InputError
from twin.model import layout as L
from twin.model.multibody import Workspace

VARIANTS = ("twin", "free")
COORDINATES = {
    "twin": ("alpha_b", "beta_b", "gamma_b"),
    "free": ("x_s", "y_s", "z_s", "alpha_s", "beta_s", "gamma_s", "alpha_b", "beta_b",
             "gamma_b"),
}
COORDINATE_UNITS = {"x_s": "m", "y_s": "m", "z_s": "m"}


class CarModel:
    """The MULTI car's nonlinear multibody model for one parameter set.

    Parameters
    ----------
    params : Params, optional
        Parameter set (default: ``config/multi_rottweil.toml``).
    variant : {"twin", "free"}
        Prescribed sledge (3 DOF) or free sledge on its guide springs (9 DOF).
    """

    def __init__(self, params: params_mod.Params | None = None, variant: str = "twin"):
        if variant not in VARIANTS:
            raise InputError(f"unknown model variant {variant!r} (choose from {VARIANTS})")
        self.params = params if params is not None else params_mod.load()
        self.variant = variant
        self.free = variant == "free"
        self.P = L.pack_params(self.params)
        self.ws = Workspace(self.free)
        self.n = self.ws.n
        self.nx = 2 * self.n
        self.coordinates = COORDINATES[variant]
        self.bearing_slice = slice(6, 9) if self.free else slice(0, 3)

    # ---- inputs ---------------------------------------------------------------------
    @staticmethod
    def inputs(f_N=(0.0, 0.0), travel_acc_m_s2: float = 0.0, sledge_q=None, sledge_qd=None,
               sledge_qdd=None, rail_m=None, rail_rate_m_s=None) -> np.ndarray:
        """One input sample: actuator forces, travel acceleration of O, prescribed sledge
        coordinates with rates and accelerations (variant "twin"), rail offsets at the six
        guide rollers with rates (variant "free")."""
        U = np.zeros(L.N_U)
        U[L.U_F:L.U_F + 2] = f_N
        U[L.U_TRAVEL_ACC] = travel_acc_m_s2
        for off, val, size in ((L.U_SQ, sledge_q, 6), (L.U_SQD, sledge_qd, 6),
                               (L.U_SQDD, sledge_qdd, 6), (L.U_RAIL, rail_m, 6),
                               (L.U_RAILD, rail_rate_m_s, 6)):
            if val is not None:
                U[off:off + size] = val
        return U

    @staticmethod
    def input_sequence(n: int, f_N=None, travel_acc_m_s2=None, sledge_q=None,
                       sledge_qd=None, sledge_qdd=None, rail_m=None,
                       rail_rate_m_s=None) -> np.ndarray:
        """``n`` input samples as rows; each argument is an array with ``n`` rows."""
        U = np.zeros((n, L.N_U))
        for off, val, size in ((L.U_F, f_N, 2), (L.U_TRAVEL_ACC, travel_acc_m_s2, 1),
                               (L.U_SQ, sledge_q, 6), (L.U_SQD, sledge_qd, 6),
                               (L.U_SQDD, sledge_qdd, 6), (L.U_RAIL, rail_m, 6),
                               (L.U_RAILD, rail_rate_m_s, 6)):
            if val is not None:
                U[:, off:off + size] = np.asarray(val, dtype=float).reshape(n, size)
        return U

    # ---- evaluation -----------------------------------------------------------------
    def evaluate(self, x: np.ndarray, U: np.ndarray | None = None):
        """(x', y): the state derivative and the outputs (layout ``Y_*``)."""
        U = self.inputs() if U is None else U
        return self.ws.evaluate(np.ascontiguousarray(x, dtype=float), U, self.P)

    def outputs(self, x: np.ndarray, U: np.ndarray | None = None) -> dict[str, float]:
        """The outputs of eq. (4) by name (see :data:`twin.model.layout.Y_NAMES`)."""
        return dict(zip(L.Y_NAMES, self.evaluate(x, U)[1].tolist(), strict=True))

    def mass_matrix(self, q: np.ndarray, U: np.ndarray | None = None) -> np.ndarray:
        U = self.inputs() if U is None else U
        return self.ws.mass_matrix(self.state(q), U, self.P)

    def generalized_forces(self, q, qd=None, U=None) -> np.ndarray:
        """Q - h of eq. (3) at (q, q'), so that M(q) q'' = Q - h."""
        U = self.inputs() if U is None else U
        return self.ws.generalized_forces(self.state(q, qd), U, self.P)

    def output_acceleration_jacobian(self, x: np.ndarray, point: str = "P0") -> np.ndarray:
        """d(output)/d(q'') at state ``x``: the point's velocity Jacobian (3 x n), in O axes
        for "P0" and "Su", in sensor axes for "cabin_imu" and "sledge_imu"."""
        from twin.model import multibody as mb
        slot, rot = {"P0": (mb.J_V_P0, None), "Su": (mb.J_V_SU, None),
                     "cabin_imu": (mb.J_V_PIMU, "cabin"), "sledge_imu": (mb.J_V_SU, "sledge")
                     }[point]
        self.evaluate(x)
        J = self.ws.J[slot].T.copy()
        if rot is None:
            return J
        R = self._sensor_rotation(x, rot)
        return R.T @ J

    def _sensor_rotation(self, x: np.ndarray, which: str) -> np.ndarray:
        """Rotation from sensor axes to O axes of an IMU at state ``x``."""
        q = x[:self.n]
        sledge = q[3:6] if self.free else np.zeros(3)
        Rs = L.rpy_matrix(sledge)
        if which == "sledge":
            return Rs @ L.rpy_matrix(self.params["imu.sledge.mount_rpy_rad"])
        Rb = Rs @ L.rpy_matrix(q[self.bearing_slice])
        return Rb @ L.rpy_matrix(self.params["imu.cabin.mount_rpy_rad"])

    def state(self, q=None, qd=None) -> np.ndarray:
        x = np.zeros(self.nx)
        if q is not None:
            x[:self.n] = q
        if qd is not None:
            x[self.n:] = qd
        return x

    def equilibrium(self, U: np.ndarray | None = None, tol: float = 1e-13) -> np.ndarray:
        """The static equilibrium under gravity (and constant inputs ``U``): the state
        with q' = 0 where Q - h = 0."""
        U = self.inputs() if U is None else U
        c = np.asarray(self.params["bearing.c_Nm_per_rad"])
        # scale the residual by the bearing stiffness so the tolerance is in radians
        scale = np.concatenate([np.full(self.n - 3, self.params["guide.k_N_per_m"]), c]) \
            if self.free else c

        def residual(q):
            return self.generalized_forces(q, None, U) / scale

        sol = optimize.root(residual, np.zeros(self.n), method="hybr", tol=tol)
        if not sol.success or np.max(np.abs(residual(sol.x))) > 1e-10:
            # hybr stalls on a stiff cubic bearing spring (the emulator's effect);
            # Levenberg-Marquardt from where it stopped gets there
            sol = optimize.root(residual, sol.x, method="lm", tol=tol)
        if not sol.success or np.max(np.abs(residual(sol.x))) > 1e-10:
            raise InputError(f"{self.params.source}: no static equilibrium found "
                             f"({sol.message})")
        return self.state(sol.x)

    def describe_state(self, x: np.ndarray) -> dict[str, float]:
        return dict(zip(self.coordinates, x[:self.n].tolist(), strict=True))
