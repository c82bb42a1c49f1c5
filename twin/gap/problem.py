"""What every candidate effect is fitted against: the twin's run over a recording, its
linearization, the band-passed residual and the noise-weighted loss.

A candidate proposes a change ``dy`` (n, 6) of the twin's predicted cabin IMU; the gap
it leaves is the residual minus that change, band-passed to the analysis band, each
channel weighted by its noise floor there, so that 1 is the floor in every channel and
the six channels add up (m/s^2 and rad/s alike).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from twin.errors import InputError
from twin.gap import spectra
from twin.gap.data import GapData
from twin.gap.linear_twin import LinearRun, LinearTwin
from twin.gap.replay import TwinReplay, replay
from twin.gap.segments import Segment, find_segments, held_out_groups
from twin.interchange import true_runs
from twin.model import layout as L
from twin.model.car import CarModel
from twin.params import Params

CABIN = slice(0, 6)  # the linear twin's output rows: the cabin IMU
LINEAR_OUTPUTS = np.arange(L.Y_CABIN_F, L.Y_CABIN_F + 6)
MIN_SCORED_S = 10.0  # the noise floor's spectra need some seconds of data
FORCE_COLUMNS = np.array([0, 1])  # positions of f1, f2 in TWIN_INPUTS
SLEDGE_COLUMNS = np.arange(3, 21)  # the sledge's q, q', q''


@dataclass
class Excess:
    """Residual energy over a set of samples, in noise-floor units per channel."""

    energy: np.ndarray  # (6,) mean square over the noise floor's, per channel
    signal: np.ndarray  # (6,) the measured signal's, same units

    @property
    def ratio(self) -> float:
        """Mean residual energy over the floor's, minus one: 0 at the floor."""
        return float(self.energy.mean() - 1.0)

    @property
    def gap(self) -> float:
        """sqrt(sum residual energy / sum signal energy), noise-weighted channels."""
        return float(np.sqrt(self.energy.sum() / self.signal.sum()))

    @property
    def floor(self) -> float:
        return float(np.sqrt(len(self.energy) / self.signal.sum()))


def after_filled(filled: np.ndarray, settle: int) -> np.ndarray:
    """Samples from each run of ``filled`` samples to ``settle`` samples past its end."""
    out = np.zeros(len(filled), dtype=bool)
    for a, b in zip(*true_runs(filled), strict=True):
        out[a:b + settle] = True
    return out


class Problem:
    """The diagnosis's working set for one recording (see the module docstring)."""

    def __init__(self, data: GapData, params: Params, settings: dict,
                 run: TwinReplay | None = None):
        self.data = data
        self.params = params
        self.settings = settings
        an = settings["analysis"]
        self.fs_hz = data.fs_hz
        need_s = an["settle_s"] + MIN_SCORED_S
        if data.duration_s < need_s:
            raise InputError(f"{data.source}: {data.duration_s:.3g} s of data; the gap "
                             f"diagnosis skips the first {an['settle_s']:g} s and needs "
                             f"{MIN_SCORED_S:g} s after them")
        self.run = run or replay(data, params)
        self.n = len(self.run.U)
        self.start = int(round(an["settle_s"] * self.fs_hz))
        self.bandpass = spectra.BandPass(an["f_lo_hz"], an["f_hi_hz"], self.fs_hz,
                                         an["filter_order"])
        self.decimate = an["decimate"]
        self.model = CarModel(params, "twin")
        self.lin = self.lin_cabin = LinearTwin(self.model, 1.0 / self.fs_hz, LINEAR_OUTPUTS)
        self._lin_p0: LinearTwin | None = None
        self.accel_shift = np.zeros((1, 3))  # what found effects change in P0's motion
        self.pred_shift = np.zeros((1, 6))  # ... and in the cabin IMU's prediction
        self.sense = None  # the sensor effect found: how the IMU reads a change
        self.motion_shift: np.ndarray | None = None  # ... and its change of the states
        self.du = self.lin.input_deviation(self.run.U)
        self.base: LinearRun = self.lin.run(self.du)
        # without their medians (biases, gravity), so the filter starts near its rest
        pred, meas = self.run.predicted, self.run.measured
        self.predicted_bp = self.bandpass(pred - np.median(pred, axis=0))
        self.measured_bp = self.bandpass(meas - np.median(meas, axis=0))
        self.residual_bp = self.measured_bp - self.predicted_bp
        self._noise(data, params, settings)
        self.segments: list[Segment] = find_segments(data.slice(0, self.n),
                                                     settings["segments"])
        # a filled gap's interpolated inputs leave the twin wrong for a settle time
        self.left_out = after_filled(data.filled[:self.n], self.start)
        self.folds = [m & ~self.left_out for m in
                      held_out_groups(self.segments, self.n, self.start,
                                      settings["ranking"]["folds"])]
        self.scored = np.zeros(self.n, dtype=bool)
        for m in self.folds:
            self.scored |= m
        self.target = self.residual_bp  # what the candidates explain (changes per round)
        self.base_states_bp = self.bandpass(self.base.X)
        f = self.forces
        self.forces_bp = self.bandpass(f - np.median(f, axis=0))

    def _noise(self, data: GapData, params: Params, settings: dict) -> None:
        f, S = spectra.noise_floor_psd(data, params, settings)
        self.bands = spectra.analysis_bands(f, settings["analysis"])
        self.noise_f, self.noise_S = f, S
        self.noise_band = spectra.band_power(f, S, self.bands)  # (nb, 6)
        # the floor in the analysis band as the band-pass passes it
        self.noise_var = spectra.floor_variance(f, S, self.bandpass.sos, self.fs_hz)
        self.weights = 1.0 / self.noise_var

    @property
    def lin_p0(self) -> LinearTwin:
        """The linear twin with P0's acceleration as its outputs (made when needed)."""
        if self._lin_p0 is None:
            self._lin_p0 = LinearTwin(self.model, 1.0 / self.fs_hz,
                                      np.arange(L.Y_A_P0, L.Y_A_P0 + 3))
        return self._lin_p0

    # ---- losses ----------------------------------------------------------------------
    def rows(self, mask: np.ndarray) -> np.ndarray:
        """The decimated sample indices of a mask (fits use these)."""
        idx = np.flatnonzero(mask)
        return idx[::self.decimate]

    @property
    def pointwise_sense(self) -> bool:
        """The IMU reads each sample's change alone (no sensor effect, or a rotation):
        the loss needs the change at its rows only."""
        return self.sense is None or getattr(self.sense, "pointwise", False)

    def sensed(self, dy_bp: np.ndarray) -> np.ndarray:
        """A change of the car's motion as the cabin IMU reads it: through the sensor
        effect found already (a rotated or late IMU reads every change rotated or late)."""
        return dy_bp if self.sense is None else self.sense(dy_bp)

    @property
    def motion(self) -> np.ndarray:
        """The car's states (n, nx) as the found effects leave them: what an effect of
        the motion itself (a cubic spring, friction) acts on."""
        return self.base.X if self.motion_shift is None else self.base.X + self.motion_shift

    @property
    def sensor_input(self) -> np.ndarray:
        """What a sensor-side effect acts on: the twin's prediction with the changes the
        found input-side effects make to the car's motion."""
        return self.predicted_bp + self.pred_shift

    def weighted_residual(self, dy_bp: np.ndarray | None, rows: np.ndarray,
                          target: np.ndarray | None = None) -> np.ndarray:
        """sqrt(w) (target - dy) at ``rows``, flattened: the least-squares vector (a
        change ``dy_bp`` is read through :meth:`sensed`)."""
        t = self.target if target is None else target
        if dy_bp is None:
            r = t[rows]
        elif self.pointwise_sense:
            r = t[rows] - self.sensed(dy_bp[rows])
        else:
            r = t[rows] - self.sensed(dy_bp)[rows]
        return (r * np.sqrt(self.weights)).ravel()

    def excess(self, dy_bp: np.ndarray | None, mask: np.ndarray,
               target: np.ndarray | None = None) -> Excess:
        t = self.target if target is None else target
        r = t[mask] if dy_bp is None else t[mask] - self.sensed(dy_bp)[mask]
        return Excess((r ** 2).mean(axis=0) / self.noise_var,
                      (self.measured_bp[mask] ** 2).mean(axis=0) / self.noise_var)

    # ---- changes of the linear twin ----------------------------------------------------
    def input_change(self, ddu: np.ndarray, columns: np.ndarray) -> np.ndarray:
        """Cabin IMU change (n, 6), band-passed, for input changes ``ddu`` on
        TWIN_INPUTS ``columns``."""
        return self.bandpass(self.lin.run(ddu, columns).Y[:, CABIN])

    def force_change(self, df: np.ndarray) -> np.ndarray:
        return self.input_change(df, FORCE_COLUMNS)

    @property
    def forces(self) -> np.ndarray:
        return self.run.U[:, L.U_F:L.U_F + 2]

    @property
    def strokes(self) -> np.ndarray:
        return self.run.Y[:, L.Y_STROKE:L.Y_STROKE + 2]

    @property
    def a_p0(self) -> np.ndarray:
        return self.run.Y[:, L.Y_A_P0:L.Y_A_P0 + 3]

