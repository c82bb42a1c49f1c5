"""A second, independent plant for the tower emulator: the car in MuJoCo.

:class:`MujocoPlant` has :class:`~twin.tower.plant.TowerPlant`'s interface and sensor
pipeline (the same drives, rails, rides, IMU noise and clock), but its mechanics are
MuJoCo's, built from the parameter file by :mod:`twin.tower.mujoco_model`; none of the
twin's equations (:mod:`twin.model.multibody`) are used. The scenario's unmodelled
effects are physics here, not the candidate formulas the native plant applies:

``structural_mode``
    a modal body of ``mass_kg`` on a slide joint along ``direction`` at the cabin IMU,
    k = m (2 pi f)^2, d = 2 zeta m (2 pi f), pushing back on the cabin; the IMU reads the
    frame's specific force plus ``gain`` times (the modal body's minus the frame's).
``actuator_lag``
    MuJoCo actuator dynamics (filterexact, time constant 1 / (2 pi bandwidth_hz)); the
    drive reports its setpoint.
``friction``
    joint frictionloss ``torque_Nm`` on the bearing hinges, a constraint as stiff as the
    closing condition (solreffriction: 2 internal steps), so Coulomb friction with
    MuJoCo's own regularization; ``smoothing_rad_s`` is not used. With MuJoCo's default
    (20 ms) the friction force lagged the reversals of a 10 Hz motion and the diagnosis
    read 4.4 N m for 5.3.
``stiffness_nonlinearity``
    the cubic torque -c_j kappa_j q_j^3, kappa_j = cubic_ratio_j / reference_rad^2: the
    bearing hinges' polynomial stiffness where MuJoCo has it (>= 3.4), else added to the
    passive forces in MuJoCo's passive callback (process-global: one dispatcher by
    model, installed once, chained to whatever was there, suspended while compiling).
``mount_compliance``, ``joint_play`` (out of the gap diagnosis's library)
    actuator i's passive part on an elastic slide along x at its mount on the frame
    (:mod:`twin.tower.mujoco_model`); for the play the spring is added here in the
    passive callback: -soft_ratio k x within |x| <= gap_m, -k (x - gap_m sign x) -
    soft_ratio k gap_m sign x outside (continuous at the gap: play whose dead band is
    not quite free).
``delay``, ``sensor_misalignment``, ``force_ripple``
    in the sensor and force models (:mod:`twin.tower.effects`); the ripple scales the
    actuator's gain at the last sample's stroke.

Timing follows the native stepper: sample k's reading is the state at t_k with input
u_k; between samples the forces, the travel acceleration and the rail forces are held
first-order (each internal step takes the value at its midpoint).
"""

from __future__ import annotations

import contextlib
import weakref

import numpy as np

from twin import params as params_mod
from twin.model.layout import pack_params
from twin.tower.effects import ForceRipple, SensorMisalignment, StreamDelay
from twin.tower.mujoco_model import (
    BEARING_JOINTS,
    SLEDGE_JOINTS,
    SUBSTEPS,
    build_mjcf,
    modal_mass_kg,
    mount_spring,
)
from twin.tower.plant import PlantParts, SensorBlock
from twin.tower.scenario import Scenario

# mujoco.set_mjcb_passive is process-global: one dispatcher, per-model handlers
_PASSIVE: dict[int, object] = {}
_CHAINED: list = []  # the callback that was installed before ours, if any


def substep_weights(substeps: int) -> np.ndarray:
    """(substeps, 4): the force held over each substep from the last four samples
    (oldest first): the cubic through them at the substep's midpoint minus h^2/24 of
    its second derivative, h the substep in samples (a hold of u over h has the
    fundamental of u(1 + (h d/dt)^2 / 24); see :meth:`MujocoPlant._step_sample`)."""
    nodes = np.array([-3.0, -2.0, -1.0, 0.0])  # the interval integrated is (-1, 0]
    h = 1.0 / substeps
    out = np.empty((substeps, 4))
    for i in range(4):
        cubic = np.polyfit(nodes, np.eye(4)[i], 3)
        mid = -1.0 + (np.arange(substeps) + 0.5) * h
        out[:, i] = np.polyval(cubic, mid) - h * h / 24 * np.polyval(np.polyder(cubic, 2), mid)
    return out


def _dispatch_passive(m, d) -> None:
    handler = _PASSIVE.get(m._address)
    if handler is not None:
        handler(m, d)
    elif _CHAINED and _CHAINED[0] is not None:
        _CHAINED[0](m, d)


@contextlib.contextmanager
def _passive_suspended():
    """The callback chain as before ours while compiling: the compiler's mj_forward
    hands the callback a model Python has no object for yet, which fails."""
    import mujoco
    ours = mujoco.get_mjcb_passive() is _dispatch_passive
    if ours:
        mujoco.set_mjcb_passive(_CHAINED[0] if _CHAINED else None)
    try:
        yield
    finally:
        if ours:
            mujoco.set_mjcb_passive(_dispatch_passive)


def register_passive(model, handler) -> None:
    """Call ``handler(m, d)`` from MuJoCo's passive-force callback for ``model`` only;
    other models keep whatever callback was installed before (installed once)."""
    import mujoco
    current = mujoco.get_mjcb_passive()
    if current is not _dispatch_passive:
        _CHAINED[:] = [current]
        mujoco.set_mjcb_passive(_dispatch_passive)
    _PASSIVE[model._address] = handler
    weakref.finalize(model, _PASSIVE.pop, model._address, None)


class MujocoPlant(PlantParts):
    """The emulated car in MuJoCo. ``advance(f_cmd)`` runs one block of len(f_cmd)
    samples and returns a :class:`~twin.tower.plant.SensorBlock`.

    Parameters
    ----------
    scenario : Scenario
    params : Params, optional
        Default: ``twin.params.load()``.
    sledge : {"free", "held"}
        "held" welds the sledge to O (the twin's 3-DOF variant at rest; for checks).
    substeps : int
        Internal MuJoCo steps per sample.
    integrator : str
        MuJoCo integrator (RK4: the modes and responses within 3e-5 of the twin at 2 substeps).
    cubic_callback : bool, optional
        The bearing's cubic stiffness in the passive callback (True) or as the joints'
        polynomial stiffness (False); default: the polynomial where MuJoCo has it.
    """

    def __init__(self, scenario: Scenario, params: params_mod.Params | None = None,
                 sledge: str = "free", substeps: int = SUBSTEPS, integrator: str = "RK4",
                 cubic_callback: bool | None = None):
        import mujoco
        self._mj = mujoco
        self.scenario = scenario
        self.params = params if params is not None else params_mod.load()
        sens = scenario["sensors"]
        self.fs_hz = sens["fs_hz"]
        self.dt_s = 1.0 / self.fs_hz
        self.substeps = int(substeps)
        rng = np.random.default_rng(scenario.seed)
        eff = scenario.effects
        self.mode_mass_kg = modal_mass_kg(scenario)
        poly = (hasattr(mujoco.MjModel, "jnt_stiffnesspoly")  # MuJoCo >= 3.4
                if cubic_callback is None else not cubic_callback)
        self.xml = build_mjcf(self.params, self.dt_s, sledge, eff, self.mode_mass_kg,
                              integrator, self.substeps, cubic_in_joints=poly)
        with _passive_suspended():
            self.model = mujoco.MjModel.from_xml_string(self.xml)
        self.data = mujoco.MjData(self.model)
        self.free = sledge == "free"
        self._index_model()
        handlers = [self._play_force(eff.get("joint_play"))]
        if not poly:
            handlers.append(self._cubic_force(eff.get("stiffness_nonlinearity")))
        self._install_passive([h for h in handlers if h is not None])
        self._init_parts(scenario, rng)
        self._P = pack_params(self.params)  # only the roller points, for the rails
        self.lagged = "actuator_lag" in eff
        self.ripple = (ForceRipple(**{k: eff["force_ripple"][k] for k in
                                      ("amplitude", "period_m", "phase_rad")})
                       if "force_ripple" in eff else None)
        self.misalignment = (SensorMisalignment(eff["sensor_misalignment"]["rpy_rad"])
                             if "sensor_misalignment" in eff else None)
        self.delay = (StreamDelay(eff["delay"]["stream"], eff["delay"]["delay_s"],
                                  self.fs_hz, 6) if "delay" in eff else None)
        self.mode_gain = eff["structural_mode"]["gain"] if "structural_mode" in eff else 0.0
        self.k = 0  # samples done
        self.equilibrium_residual = self.settle()
        self._u = np.zeros(2)      # force input of the last sample (ctrl), N
        self._u_hist = np.zeros((4, 2))  # ... and of the three before it, oldest first
        self._weights = substep_weights(self.substeps)
        self._acc = 0.0            # travel acceleration of the last sample, m/s^2
        self._rail_f = np.zeros(self.model.nv)  # rail generalized force, last sample
        self._rail_key = None      # the roller forces it was made of, N
        self._forward(self._u, 0.0, self._rail_f)

    # ---- model bookkeeping ------------------------------------------------------
    def _index_model(self) -> None:
        mj, m = self._mj, self.model
        def dof(name):
            return int(m.jnt_dofadr[mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, name)])
        self.bearing_dofs = np.array([dof(n) for n in BEARING_JOINTS])
        self.stroke_dofs = np.array([dof(f"l_{i}") for i in (1, 2)])
        self.sledge_dofs = (np.array([dof(n) for n in SLEDGE_JOINTS]) if self.free
                            else np.zeros(0, int))
        self.z_dof = dof("z_s") if self.free else None
        self.g = float(self.params["gravity.g_m_per_s2"])
        self.mass_total_kg = float(m.body_mass[1:].sum())
        names = [mj.mj_id2name(m, mj.mjtObj.mjOBJ_SENSOR, k) for k in range(m.nsensor)]
        adr = {n: int(m.sensor_adr[k]) for k, n in enumerate(names)}
        self._s_cabin = np.r_[adr["cabin_imu_f"]:adr["cabin_imu_f"] + 3,
                              adr["cabin_imu_w"]:adr["cabin_imu_w"] + 3]
        self._s_sledge = np.r_[adr["sledge_imu_f"]:adr["sledge_imu_f"] + 3,
                               adr["sledge_imu_w"]:adr["sledge_imu_w"] + 3]
        self._s_mode = (np.arange(adr["mode_imu_f"], adr["mode_imu_f"] + 3)
                        if "mode_imu_f" in adr else None)
        if self.free:
            self.roller_sites = [mj.mj_name2id(m, mj.mjtObj.mjOBJ_SITE, f"roller{j}")
                                 for j in range(6)]
            self.roller_normals = np.array([[1.0, 0, 0]] * 4 + [[0, 1.0, 0]] * 2)
        self._jac = np.zeros((3, m.nv))

    def _install_passive(self, handlers: list) -> None:
        """Register the extra passive forces (each ``handler(m, d)``) for this model."""
        if not handlers:
            return

        def passive(m, d):
            for handler in handlers:
                handler(m, d)
        register_passive(self.model, passive)

    def _play_force(self, play):
        """The passive force of ``joint_play``'s mount spring (module docstring), or None."""
        if play is None:
            return None
        mj, m = self._mj, self.model
        jid = mj.mj_name2id(m, mj.mjtObj.mjOBJ_JOINT, f"mount_{int(play['actuator'])}")
        qadr, dof = int(m.jnt_qposadr[jid]), int(m.jnt_dofadr[jid])
        k, _ = mount_spring(self.params, play)
        soft, gap = play["soft_ratio"] * k, play["gap_m"]

        def force(m, d):
            x = d.qpos[qadr]
            outside = max(abs(x) - gap, 0.0)
            d.qfrc_passive[dof] -= soft * x + (k - soft) * outside * np.sign(x)
        return force

    def _cubic_force(self, nl):
        """The bearing's cubic spring as a passive force (MuJoCo < 3.4), or None."""
        if nl is None:
            return None
        c = np.asarray(self.params["bearing.c_Nm_per_rad"], float)
        kappa = np.asarray(nl["cubic_ratio"], float) / nl["reference_rad"] ** 2
        ck, qadr = c * kappa, self.bearing_dofs  # hinges only: qpos index = dof index
        dofs = self.bearing_dofs

        def cubic(m, d):
            q = d.qpos[qadr]
            d.qfrc_passive[dofs] -= ck * q * q * q
        return cubic

    # ---- stepping ---------------------------------------------------------------
    def _set_inputs(self, u, acc, rail_f) -> None:
        d = self.data
        d.ctrl[:] = u
        self.model.opt.gravity[2] = -(self.g + acc)
        d.qfrc_applied[:] = rail_f
        if self.free:  # the propulsion holds the weight (fed forward)
            d.qfrc_applied[self.z_dof] += self.mass_total_kg * (self.g + acc)

    def _forward(self, u, acc, rail_f) -> None:
        self._set_inputs(u, acc, rail_f)
        self._mj.mj_forward(self.model, self.data)

    def _rail_force(self, off, rate) -> np.ndarray:
        """Generalized force of the rail unevenness at the rollers: each roller's spring
        and damper see the rail's offset r and rate r' along the roller normal n, which
        adds (k r + d r') n at the roller point (linear superposition)."""
        if not self.free:
            return np.zeros(self.model.nv)
        mj, m, d = self._mj, self.model, self.data
        f = self.params["guide.k_N_per_m"] * off + self.params["guide.d_Ns_per_m"] * rate
        if self._rail_key is not None and np.array_equal(f, self._rail_key):
            return self._rail_f  # a car at rest: the same preload (a Jacobian per roller saved)
        self._rail_key = f
        out = np.zeros(m.nv)
        for j, site in enumerate(self.roller_sites):
            mj.mj_jacSite(m, d, self._jac, None, site)
            out += f[j] * (self.roller_normals[j] @ self._jac)
        return out

    def _step_sample(self, u, acc, rail_f) -> None:
        """Integrate from the last sample to this one.

        MuJoCo holds a force over each substep; it gets the value of the cubic through
        this sample and the three before it at the substep's midpoint, less h^2/24 of
        the cubic's second derivative there (:func:`substep_weights`), so that the held
        force has the samples' own fundamental: the tower's forces are continuous, and
        a plain midpoint hold would lower a sampled sine by (2 pi f h)^2 / 24 and a
        parabola lag it by (2 pi f / fs)^3 / 12 (1e-4 and 5e-5 at 16 Hz, 1 kHz and two
        substeps), errors that bias an identification by more than its standard errors;
        this scheme leaves 3e-6 and 3e-7 there. Travel acceleration and rail forces are
        smooth and small: held linearly.
        """
        mj, m, d = self._mj, self.model, self.data
        a0, r0 = self._acc, self._rail_f
        self._u_hist = np.vstack([self._u_hist[1:], u])
        forces = self._weights @ self._u_hist  # (substeps, 2)
        n = self.substeps
        for s in range(n):
            w = (s + 0.5) / n
            self._set_inputs(forces[s], a0 + w * (acc - a0), r0 + w * (rail_f - r0))
            mj.mj_step(m, d)
        self._forward(u, acc, rail_f)
        self._u, self._acc, self._rail_f = u.copy(), acc, rail_f

    def advance(self, f_cmd: np.ndarray) -> SensorBlock:
        """Run ``len(f_cmd)`` samples with force setpoints ``f_cmd`` (n, 2), N."""
        d, m = self.data, self.model
        n = len(f_cmd)
        k0 = self.k + 1
        s, v, a = self.travel_at(k0, n)
        if self.free:
            rail_off, rail_rate = self.rails.at_rollers(self._P, s, v)
        cabin = np.empty((n, 6))
        sledge_imu = np.empty((n, 6))
        act = np.zeros((n, 2, 5))
        applied = np.zeros((n, 2))
        sledge = np.zeros((n, 18))
        u = np.zeros(2)
        for j in range(n):
            stroke = d.qpos[self.stroke_dofs].copy()
            rate = d.qvel[self.stroke_dofs].copy()
            for i in range(2):
                st = self.drives[i].step(float(f_cmd[j, i]), float(rate[i]), self.dt_s)
                act[j, i] = (st.force_N, st.i_q_A, st.i_d_A, st.u_q_V, st.u_d_V)
                if self.lagged:  # the drive reports its setpoint, MuJoCo lags the force
                    act[j, i, 0] = f_cmd[j, i]
                    u[i] = f_cmd[j, i]
                else:
                    u[i] = st.force_N
                if self.ripple is not None:
                    m.actuator_gainprm[i, 0] = self.ripple.applied(1.0, float(stroke[i]))
            rail_f = (self._rail_force(rail_off[j], rail_rate[j]) if self.free
                      else self._rail_f)
            self._step_sample(u, float(a[j]), rail_f)
            applied[j] = d.actuator_force
            cabin[j] = d.sensordata[self._s_cabin]
            if self._s_mode is not None:
                cabin[j, :3] += self.mode_gain * (d.sensordata[self._s_mode] - cabin[j, :3])
            sledge_imu[j] = d.sensordata[self._s_sledge]
            if self.free:
                q = self.sledge_dofs
                sledge[j] = np.concatenate([d.qpos[q], d.qvel[q], d.qacc[q]])
        self.k += n
        return self._sense(k0, cabin, sledge_imu, act, applied,
                           np.column_stack([s, v, a]), sledge)

    def _sense(self, k0, cabin_true, sledge_true, act, applied, travel, sledge_truth
               ) -> SensorBlock:
        if self.misalignment is not None:
            self.misalignment.apply_cabin(cabin_true)
        cabin = self.cabin_imu.measure(cabin_true)
        sledge = self.sledge_imu.measure(sledge_true)
        act = act.copy()
        act[:, :, 0] += self.force_noise * self.rng.standard_normal((len(act), 2))
        if self.delay is not None:
            if self.delay.stream == "cabin":
                cabin = self.delay.apply(cabin)
            elif self.delay.stream == "sledge":
                sledge = self.delay.apply(sledge)
            else:
                act = self.delay.apply(act.reshape(len(act), 10)).reshape(len(act), 2, 5)
        return SensorBlock(self.clock.ns(k0 * self.dt_s), self.clock.dt_ns(self.dt_s),
                           cabin, sledge, act, travel, cabin_true, applied, sledge_truth)

    # ---- equilibrium ------------------------------------------------------------
    def settle(self, tol: float = 1e-13, max_iter: int = 30) -> float:
        """Put the car at its static equilibrium under gravity, found by MuJoCo itself:
        Newton's method on qacc(qpos) = 0 at rest (no force, no travel acceleration),
        the Jacobian by central differences of ``mj_forward``. Friction loss is off
        while solving (with it, every pose near the equilibrium is one). Returns the
        largest remaining |qacc| (rad/s^2 or m/s^2)."""
        m, d = self.model, self.data
        fric = m.dof_frictionloss.copy()
        m.dof_frictionloss[:] = 0.0
        zero_f, nv = np.zeros(m.nv), m.nv
        d.qvel[:] = 0.0
        d.act[:] = 0.0

        def qacc(q):
            d.qpos[:] = q
            self._forward(np.zeros(2), 0.0, zero_f)
            return d.qacc.copy()

        q = d.qpos.copy()
        h = 1e-7
        try:
            for _ in range(max_iter):
                r = qacc(q)
                J = np.empty((nv, nv))
                for k in range(nv):
                    e = np.zeros(nv)
                    e[k] = h
                    J[:, k] = (qacc(q + e) - qacc(q - e)) / (2 * h)
                dq = np.linalg.solve(J, r)
                q = q - dq
                if np.abs(dq).max() < tol:
                    break
            res = float(np.abs(qacc(q)).max())
        finally:
            m.dof_frictionloss[:] = fric
        d.time = 0.0
        return res

    def bearing_angles(self) -> np.ndarray:
        """alpha_b, beta_b, gamma_b now (rad)."""
        return self.data.qpos[self.model.jnt_qposadr[
            [self._mj.mj_name2id(self.model, self._mj.mjtObj.mjOBJ_JOINT, n)
             for n in BEARING_JOINTS]]].copy()
