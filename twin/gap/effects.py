"""The candidate effects: augmentations of the twin with few physical parameters.

Each candidate proposes a change of the twin's predicted cabin IMU and fits its
parameters to a set of samples (:class:`~twin.gap.problem.Problem`, noise-weighted
least squares on the band-passed residual). Where the effect acts decides how its
change is formed:

======================  ===========================================================
effect                  acts on, and the change it makes
======================  ===========================================================
parameter_error         bearing stiffness c and damping d (eq. 5: K, D) re-fitted
structural_mode         an elastic mode the cabin IMU sees: base-excited oscillator
                        on P0's acceleration along one direction
actuator_lag            the applied force lags the reported one (first-order loop)
delay                   one stream (cabin IMU, actuators, sledge IMU) is late
force_ripple            f (1 + a sin(2 pi l / tau_p + phi)), tau_p the pole pitch
stiffness_nonlinearity  bearing torque -c q (1 + kappa q^2) (cubic, all three axes)
friction                bearing torque -T tanh(q' / w) (smoothed Coulomb, all axes)
sensor_misalignment     the cabin IMU's axes rotated by (roll, pitch, yaw)
======================  ===========================================================

Effects on the inputs and in the mechanics change the linear twin's response
(:mod:`twin.gap.linear_twin`); effects on the sensor change the prediction itself.
"""

from __future__ import annotations

import numpy as np
from scipy import optimize, signal

from twin.gap.candidate import Candidate, Fit, combine, linear_fit, lsq, time_shift
from twin.gap.mode import StructuralMode
from twin.gap.problem import CABIN, FORCE_COLUMNS, SLEDGE_COLUMNS, Problem
from twin.gap.refit import ParameterError
from twin.model.layout import rpy_matrix

EFFECT_NAMES = ("parameter_error", "structural_mode", "actuator_lag", "delay",
                "force_ripple", "stiffness_nonlinearity", "friction", "sensor_misalignment")
DELAY_STREAMS = ("cabin", "actuator", "sledge")
REFERENCE_RAD = 1e-3  # the cubic spring's ratio is reported at this angle


class SensorMisalignment(Candidate):
    """The cabin IMU's axes rotated by (roll, pitch, yaw) against the frame's: the IMU
    reads y R for the twin's y (both its accelerometer and its gyro)."""

    name = "sensor_misalignment"
    n_params = 3

    @staticmethod
    def change(prob, rpy):
        R = rpy_matrix(rpy) - np.eye(3)
        p = prob.sensor_input
        return np.hstack([p[:, 0:3] @ R, p[:, 3:6] @ R])

    def redo(self, prob, params):
        return self.change(prob, params["rpy_rad"])

    def transform(self, prob, params):
        """How the rotated IMU reads a change of the motion."""
        R = rpy_matrix(params["rpy_rad"])

        def read(dy):
            return np.hstack([dy[:, 0:3] @ R, dy[:, 3:6] @ R])
        read.pointwise = True  # sample by sample: the loss may read its rows alone
        return read

    def fit(self, prob, mask):
        rows = prob.rows(mask)
        rpy = lsq(lambda v: prob.weighted_residual(self.change(prob, v), rows), np.zeros(3),
                   bounds=(-0.3, 0.3), x_scale=0.01, max_nfev=prob.settings["fit"]["max_nfev"])
        return Fit(self.name, {"rpy_rad": rpy.tolist()}, self.n_params,
                   self.change(prob, rpy))

    def signature(self, prob, fit):
        deg = np.degrees(fit.params["rpy_rad"])
        return [f"cabin IMU rotated by roll {deg[0]:.2f}, pitch {deg[1]:.2f}, "
                f"yaw {deg[2]:.2f} deg"]


class Delay(Candidate):
    """One stream late against the others by ``delay_s`` (its samples carry earlier
    times than they were taken at): the cabin IMU, the actuators' force reports or the
    sledge IMU. A response to a shifted input is the shifted response (the linear twin
    is time invariant), so each stream's share of the prediction is shifted as a whole.
    Parameters: which stream, and the delay."""

    name = "delay"
    n_params = 2

    input_side = True  # a late actuator or sledge stream (a late cabin IMU is not)

    def _parts(self, prob: Problem) -> dict[str, np.ndarray]:
        cache = prob.__dict__.setdefault("_delay_parts", {})
        if id(prob.lin) not in cache:
            du = prob.du
            forced = prob.input_change(du[:, FORCE_COLUMNS], FORCE_COLUMNS)
            sledge = prob.input_change(du[:, SLEDGE_COLUMNS], SLEDGE_COLUMNS)
            cache[id(prob.lin)] = {"actuator": forced, "sledge": sledge}
        parts = dict(cache[id(prob.lin)])
        parts["cabin"] = prob.sensor_input if prob.lin is prob.lin_cabin \
            else np.zeros_like(parts["actuator"])
        return parts

    def motion_change(self, prob, params):
        """A late input stream: the states' share of that stream, shifted (a late cabin
        IMU leaves the motion as it is)."""
        stream = params["stream"]
        if stream == "cabin":
            return None
        cache = prob.__dict__.setdefault("_delay_states", {})
        if stream not in cache:
            cols = FORCE_COLUMNS if stream == "actuator" else SLEDGE_COLUMNS
            cache[stream] = prob.lin_cabin.run(prob.du[:, cols], cols).X
        part = cache[stream]
        return time_shift(part, -params["delay_s"] * prob.fs_hz) - part

    def transform(self, prob, params):
        """How a late cabin IMU reads a change of the motion: late (None when the late
        stream is an input, not the IMU)."""
        if params["stream"] != "cabin":
            return None
        samples = params["delay_s"] * prob.fs_hz
        return lambda dy: time_shift(dy, samples)

    def redo(self, prob, params):
        return self.change(prob, params["stream"], params["delay_s"])

    def change(self, prob, stream, delay_s, rows=None):
        if prob.sense is not None:
            rows = None  # the IMU reads the change through a filter: it needs all samples
        part = self._parts(prob)[stream]
        samples = delay_s * prob.fs_hz
        # a late cabin IMU reads y(t - d); late inputs act at t + d of their stamps
        shifted = time_shift(part, samples if stream == "cabin" else -samples, rows)
        if rows is None:
            return shifted - part
        shifted[rows] -= part[rows]
        return shifted

    def fit(self, prob, mask):
        rows = prob.rows(mask)
        span = prob.settings["fit"]["max_delay_s"]
        grid = np.arange(0.0, span + 1e-12, 1.0 / prob.fs_hz)  # a stream is late, never early
        best = None
        for stream in DELAY_STREAMS:
            costs = [np.sum(prob.weighted_residual(self.change(prob, stream, d, rows),
                                                   rows) ** 2) for d in grid]
            k = int(np.argmin(costs))
            lo, hi = grid[max(k - 1, 0)], grid[min(k + 1, len(grid) - 1)]
            sol = optimize.minimize_scalar(
                lambda d, s=stream: np.sum(prob.weighted_residual(
                    self.change(prob, s, d, rows), rows) ** 2), bounds=(lo, hi),
                method="bounded",
                options={"xatol": 1e-6})
            if best is None or sol.fun < best[0]:
                best = (sol.fun, stream, float(sol.x))
        _, stream, d = best
        return Fit(self.name, {"stream": stream, "delay_s": d}, self.n_params,
                   self.change(prob, stream, d))

    def signature(self, prob, fit):
        p = fit.params
        return [f"the {p['stream']} stream {'late' if p['delay_s'] >= 0 else 'early'} by "
                f"{abs(p['delay_s']) * 1e3:.2f} ms against the others"]


class ActuatorLag(Candidate):
    """The force applied lags the one reported by a first-order loop of bandwidth b
    (a current loop or electrical dynamics slower than the drive assumes)."""

    name = "actuator_lag"
    n_params = 1
    input_side = True

    def redo(self, prob, params):
        return self.change(prob, params["bandwidth_hz"])

    @staticmethod
    def lag(f: np.ndarray, bandwidth_hz: float, fs_hz: float) -> np.ndarray:
        """The first-order lag 1 / (1 + s / w) of samples ``f`` taken as a first-order
        hold (as the twin and a drive's continuous force), exactly at the samples:
        y_{k+1} = a y_k + g0 f_k + g1 (f_{k+1} - f_k), a = exp(-w h)."""
        wh = 2 * np.pi * bandwidth_hz / fs_hz
        a = np.exp(-wh)
        g0 = 1.0 - a
        g1 = 1.0 - g0 / wh
        return signal.lfilter([g1, g0 - g1], [1.0, -a], f, axis=0)

    def motion_change(self, prob, params):
        """The states' change under the lagged force (unfiltered, about the equilibrium)."""
        f = prob.du[:, FORCE_COLUMNS]
        lagged = self.lag(f, params["bandwidth_hz"], prob.fs_hz)
        return prob.lin_cabin.run(lagged - f, FORCE_COLUMNS).X

    def change(self, prob, bandwidth_hz):
        f = prob.forces_bp  # the lag and the twin are linear: band-pass their input
        lagged = self.lag(f, bandwidth_hz, prob.fs_hz)
        return prob.lin.run(lagged - f, FORCE_COLUMNS).Y[:, CABIN]

    def fit(self, prob, mask):
        cfg = prob.settings["fit"]
        rows = prob.rows(mask)

        def cost(logb):
            return np.sum(prob.weighted_residual(self.change(prob, np.exp(logb)), rows) ** 2)

        grid = np.linspace(np.log(cfg["lag_bandwidth_lo_hz"]),
                           np.log(cfg["lag_bandwidth_hi_hz"]), 13)
        k = int(np.argmin([cost(g) for g in grid]))
        sol = optimize.minimize_scalar(cost, bounds=(grid[max(k - 1, 0)],
                                                     grid[min(k + 1, len(grid) - 1)]),
                                       method="bounded", options={"xatol": 1e-4})
        b = float(np.exp(sol.x))
        return Fit(self.name, {"bandwidth_hz": b}, self.n_params, self.change(prob, b))

    def signature(self, prob, fit):
        b = fit.params["bandwidth_hz"]
        return [f"applied force lags the reported by a {b:.1f} Hz first-order loop "
                f"({np.degrees(np.arctan(10.0 / b)):.0f} deg at 10 Hz)"]


class ForceRipple(Candidate):
    """The PMLSM's force ripple periodic in the stroke l with the pole pitch tau_p
    (config ``pmlsm.pole_pitch_m``): f (1 + a sin(2 pi l / tau_p + phi)). Linear in
    (a cos phi, a sin phi); the sin phi part is a force gain at the strokes' rest."""

    name = "force_ripple"
    n_params = 2
    input_side = True

    @staticmethod
    def _regressors(prob):
        k = 2 * np.pi / prob.params["pmlsm.pole_pitch_m"]
        f, l = prob.forces, prob.strokes
        return [prob.force_change(f * np.sin(k * l)), prob.force_change(f * np.cos(k * l))]

    def redo(self, prob, params):
        a, phi = params["amplitude"], params["phase_rad"]
        return combine((a * np.cos(phi), a * np.sin(phi)), self._regressors(prob))

    def fit(self, prob, mask):
        tau = prob.params["pmlsm.pole_pitch_m"]
        rows = prob.rows(mask)
        regs = self._regressors(prob)
        A, B = linear_fit(prob, rows, regs)
        params = {"amplitude": float(np.hypot(A, B)), "phase_rad": float(np.arctan2(B, A)),
                  "period_m": tau}
        return Fit(self.name, params, self.n_params, combine((A, B), regs))

    def signature(self, prob, fit):
        p = fit.params
        return [f"force ripple {100 * p['amplitude']:.2f} % over the pole pitch "
                f"{p['period_m'] * 1e3:.1f} mm, phase {p['phase_rad']:.2f} rad (force gain "
                f"{1 + p['amplitude'] * np.sin(p['phase_rad']):.4f} at rest)"]


class StiffnessNonlinearity(Candidate):
    """A cubic bearing spring: -c_j q_j (1 + kappa q_j^2) on the three Cardan axes
    (amplitude-dependent stiffness at the bearing or rollers). Parameter kappa
    (1/rad^2), the same ratio on every axis."""

    name = "stiffness_nonlinearity"
    n_params = 1
    input_side = True

    def redo(self, prob, params):
        return self.change(prob, params["kappa_per_rad2"])

    def change(self, prob, kappa):
        c = np.asarray(prob.params["bearing.c_Nm_per_rad"])
        dy = prob.lin.bearing_change(prob.motion, c * kappa, np.zeros(3), np.ones(3))
        return prob.bandpass(dy[:, CABIN])

    def fit(self, prob, mask):
        rows = prob.rows(mask)
        c = np.asarray(prob.params["bearing.c_Nm_per_rad"])
        q_eq = prob.lin.q_eq
        q = q_eq + prob.motion[:, :3]
        tau = -c * (q ** 3 - q_eq ** 3)  # per unit kappa, about the twin's motion
        reg = prob.bandpass(prob.lin.run_torque(tau).Y[:, CABIN])
        (k0,) = linear_fit(prob, rows, [reg])
        scale = max(abs(k0), 1e3)
        (kappa,) = lsq(lambda v: prob.weighted_residual(self.change(prob, v[0]), rows),
                        [k0], x_scale=scale, max_nfev=prob.settings["fit"]["max_nfev"] // 3)
        params = {"kappa_per_rad2": float(kappa),
                  "cubic_ratio_at_1mrad": float(kappa * REFERENCE_RAD ** 2)}
        return Fit(self.name, params, self.n_params, self.change(prob, kappa))

    def signature(self, prob, fit):
        r = fit.params["cubic_ratio_at_1mrad"]
        return [f"bearing stiffness {'hardens' if r > 0 else 'softens'}: secant "
                f"{100 * r:+.2f} % at 1 mrad (kappa {fit.params['kappa_per_rad2']:.3g} / rad^2)"]


class Friction(Candidate):
    """Smoothed Coulomb friction at the bearing: -T tanh(q'_j / w) on each Cardan axis
    (friction or play at the bearing or the actuator guides). Parameters T (N m, the
    same on every axis) and w (rad/s)."""

    name = "friction"
    n_params = 2
    input_side = True

    def redo(self, prob, params):
        return self.change(prob, params["torque_Nm"], params["smoothing_rad_s"])

    def change(self, prob, T, w):
        dy = prob.lin.bearing_change(prob.motion, np.zeros(3), np.full(3, T), np.full(3, w))
        return prob.bandpass(dy[:, CABIN])

    def fit(self, prob, mask):
        rows = prob.rows(mask)
        w0 = prob.settings["fit"]["friction_w_rad_s"]
        qd = prob.motion[:, 3:6]
        reg = prob.bandpass(prob.lin.run_torque(-np.tanh(qd / w0)).Y[:, CABIN])
        (T0,) = linear_fit(prob, rows, [reg])
        T0 = max(T0, 1e-3)
        x = lsq(lambda v: prob.weighted_residual(self.change(prob, v[0], np.exp(v[1])), rows),
                 [T0, np.log(w0)], bounds=([0.0, np.log(1e-6)], [np.inf, np.log(1.0)]),
                 x_scale=[T0, 1.0], max_nfev=prob.settings["fit"]["max_nfev"] // 2)
        T, w = float(x[0]), float(np.exp(x[1]))
        return Fit(self.name, {"torque_Nm": T, "smoothing_rad_s": w}, self.n_params,
                   self.change(prob, T, w))

    def signature(self, prob, fit):
        p = fit.params
        return [f"Coulomb friction {p['torque_Nm']:.3g} N m at the bearing "
                f"(smoothed over {p['smoothing_rad_s']:.2g} rad/s)"]


def accel_change(prob: Problem, fit: Fit) -> np.ndarray:
    """(n, 3) the band-passed change of P0's acceleration (O axes) that a fitted effect
    makes: the base a structural mode feels, when found together with it."""
    cand = CANDIDATES[fit.effect]
    if not cand.input_side or (fit.effect == "delay" and fit.params["stream"] == "cabin"):
        return np.zeros((prob.n, 3))
    prob.lin = prob.lin_p0
    try:
        return cand.redo(prob, fit.params)[:, :3]
    finally:
        prob.lin = prob.lin_cabin


CANDIDATES: dict[str, Candidate] = {c.name: c for c in (
    ParameterError(), StructuralMode(), ActuatorLag(), Delay(), ForceRipple(),
    StiffnessNonlinearity(), Friction(), SensorMisalignment())}
assert tuple(CANDIDATES) == EFFECT_NAMES
