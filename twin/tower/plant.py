"""The tower emulator's plant: the free-sledge car with real drives, rails and rides.

It is deliberately not the twin: 9 DOF (the sledge rides on its guide rollers and
answers the damping forces), PMLSM drives with PI current loops, rail unevenness while
travelling, and the scenario's unmodelled effects. It advances block by block and
returns what the sensors would read, on the sensor clock.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin import params as params_mod
from twin.model import layout as L
from twin.model.car import CarModel
from twin.model.pmlsm import make_drive
from twin.sim.stepper import Stepper
from twin.tower.effects import build_effects, set_bearing_effects
from twin.tower.rail import RailProfiles
from twin.tower.ride import RidePlan
from twin.tower.scenario import Scenario
from twin.tower.sensors import ImuModel, SensorClock


@dataclass
class SensorBlock:
    """``n`` samples of every stream, as the sensors read them."""

    t0_ns: int  # sensor-clock time of the first sample
    dt_ns: int
    cabin: np.ndarray  # (n, 6): specific force m/s^2, rate rad/s in sensor axes
    sledge: np.ndarray  # (n, 6)
    actuator: np.ndarray  # (n, 2, 5): force N, i_q A, i_d A, u_q V, u_d V
    travel: np.ndarray  # (n, 3): s m, v m/s, a m/s^2
    truth_cabin: np.ndarray  # (n, 6): noise-free cabin IMU (for checks, not published)
    force_applied: np.ndarray  # (n, 2): what really acts on the car (not published)
    truth_sledge: np.ndarray  # (n, 18): the sledge's q, q', q'' (not published)


def make_plant(scenario: Scenario, params: params_mod.Params | None = None):
    """The scenario's plant (``[plant] model``): :class:`TowerPlant` ("native", the
    free-sledge model of twin.model.multibody) or
    :class:`~twin.tower.mujoco_plant.MujocoPlant` ("mujoco", the car built in MuJoCo;
    imported only then, so the native path does not need mujoco)."""
    if scenario["plant"]["model"] == "mujoco":
        from twin.tower.mujoco_plant import MujocoPlant
        return MujocoPlant(scenario, params)
    return TowerPlant(scenario, params)


class PlantParts:
    """What every plant of the emulator has around its mechanics: the scenario's drives,
    rails, rides, IMUs, force-reading noise and sensor clock, and the sample clock."""

    params: params_mod.Params
    dt_s: float
    k: int

    def _init_parts(self, scenario: Scenario, rng: np.random.Generator) -> None:
        """Set the parts up (``params`` and ``dt_s`` set before)."""
        sens = scenario["sensors"]
        self.drives = [make_drive(self.params, scenario["plant"]["drive"]) for _ in range(2)]
        rail = scenario["rail"]
        self.rails = RailProfiles(rail["roughness_m"], rail["correlation_length_m"],
                                  rail["shaft_length_m"], rng)
        self.ride = RidePlan(scenario["ride"]["trips"], scenario["ride"]["period_s"],
                             self.dt_s)
        self.cabin_imu = ImuModel(sens, rng)
        self.sledge_imu = ImuModel(sens, rng)
        self.force_noise = sens["force_noise_N"]
        self.rng = rng
        self.clock = SensorClock(sens["clock_offset_s"], sens["clock_drift_ppm"])

    @property
    def t_s(self) -> float:
        return self.k * self.dt_s

    def travel_at(self, k0: int, n: int):
        t = (k0 + np.arange(n)) * self.dt_s
        return self.ride.at(t)


class TowerPlant(PlantParts):
    """The emulated car. ``advance(f_cmd)`` runs one block of len(f_cmd) samples."""

    def __init__(self, scenario: Scenario, params: params_mod.Params | None = None):
        self.scenario = scenario
        self.params = params if params is not None else params_mod.load()
        sens = scenario["sensors"]
        self.fs_hz = sens["fs_hz"]
        self.dt_s = 1.0 / self.fs_hz
        rng = np.random.default_rng(scenario.seed)
        self.model = CarModel(self.params, "free")
        set_bearing_effects(self.model.P, scenario.effects)  # before the equilibrium
        self.stepper = Stepper(self.model, self.dt_s)
        self._init_parts(scenario, rng)
        self.effects = build_effects(scenario.effects, self.fs_hz)
        self.k = 0  # samples done
        self.last_y = self.model.evaluate(self.stepper.x, self.stepper.u_last)[1]

    def advance(self, f_cmd: np.ndarray) -> SensorBlock:
        """Run ``len(f_cmd)`` samples with force setpoints ``f_cmd`` (n, 2), N."""
        n = len(f_cmd)
        k0 = self.k + 1
        s, v, a = self.travel_at(k0, n)
        rail_off, rail_rate = self.rails.at_rollers(self.model.P, s, v)
        Y = np.empty((n, L.N_Y))
        act = np.zeros((n, 2, 5))
        applied = np.zeros((n, 2))
        sledge = np.empty((n, 18))
        lag = self.effects.get("actuator_lag")
        ripple = self.effects.get("force_ripple")
        U = np.zeros(L.N_U)
        for j in range(n):
            for i in range(2):
                st = self.drives[i].step(float(f_cmd[j, i]),
                                         float(self.last_y[L.Y_STROKE_RATE + i]), self.dt_s)
                force = st.force_N
                act[j, i] = (force, st.i_q_A, st.i_d_A, st.u_q_V, st.u_d_V)
                if lag is not None:  # the drive reports its setpoint, the force lags
                    act[j, i, 0] = f_cmd[j, i]
                    force = lag.applied(i, f_cmd[j, i])
                if ripple is not None:
                    force = ripple.applied(force, float(self.last_y[L.Y_STROKE + i]))
                applied[j, i] = force
            U[L.U_F:L.U_F + 2] = applied[j]
            U[L.U_TRAVEL_ACC] = a[j]
            U[L.U_RAIL:L.U_RAIL + 6] = rail_off[j]
            U[L.U_RAILD:L.U_RAILD + 6] = rail_rate[j]
            self.last_y = self.stepper.step(U)
            Y[j] = self.last_y
            x, xdot = self.stepper.x, self.stepper.derivative
            sledge[j] = np.concatenate([x[:6], x[9:15], xdot[9:15]])
        self.k += n
        return self._sense(k0, Y, act, applied, np.column_stack([s, v, a]), sledge)

    def _sense(self, k0, Y, act, applied, travel, sledge_truth) -> SensorBlock:
        cabin_true = Y[:, L.Y_CABIN_F:L.Y_CABIN_F + 6].copy()
        sledge_true = Y[:, L.Y_SLEDGE_F:L.Y_SLEDGE_F + 6].copy()
        if "structural_mode" in self.effects:
            self.effects["structural_mode"].apply_cabin(Y[:, L.Y_A_P0:L.Y_A_P0 + 3],
                                                        cabin_true)
        if "sensor_misalignment" in self.effects:
            self.effects["sensor_misalignment"].apply_cabin(cabin_true)
        cabin = self.cabin_imu.measure(cabin_true)
        sledge = self.sledge_imu.measure(sledge_true)
        act = act.copy()
        act[:, :, 0] += self.force_noise * self.rng.standard_normal((len(act), 2))
        delay = self.effects.get("delay")
        if delay is not None:
            if delay.stream == "cabin":
                cabin = delay.apply(cabin)
            elif delay.stream == "sledge":
                sledge = delay.apply(sledge)
            else:
                act = delay.apply(act.reshape(len(act), 10)).reshape(len(act), 2, 5)
        return SensorBlock(self.clock.ns(k0 * self.dt_s), self.clock.dt_ns(self.dt_s),
                           cabin, sledge, act, travel, cabin_true, applied, sledge_truth)
