"""What every candidate effect is: a class that fits a few physical parameters to the
residual of a :class:`~twin.gap.problem.Problem` and says what its change is
(:class:`Fit`), and the small least-squares helpers the candidates share."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import optimize

from twin.gap.problem import Problem


@dataclass
class Fit:
    """A candidate's parameters and the change they make (band-passed, all samples)."""

    effect: str
    params: dict
    n_params: int
    dy_bp: np.ndarray


def lsq(fun, x0, bounds=(-np.inf, np.inf), max_nfev=60, x_scale=1.0):
    sol = optimize.least_squares(fun, x0, bounds=bounds, max_nfev=max_nfev,
                                 x_scale=x_scale, method="trf")
    return sol.x


def linear_fit(prob: Problem, rows: np.ndarray, regressors: list[np.ndarray]) -> np.ndarray:
    """Coefficients of band-passed changes that best explain the target at ``rows``."""
    A = np.column_stack([prob.weighted_residual(None, rows, target=prob.sensed(r))
                         for r in regressors])
    b = prob.weighted_residual(None, rows)
    coef, *_ = np.linalg.lstsq(A, b, rcond=None)
    return coef


def combine(coef, regressors):
    return sum(c * r for c, r in zip(coef, regressors, strict=True))


def time_shift(x: np.ndarray, samples: float, rows: np.ndarray | None = None) -> np.ndarray:
    """x(t - samples) by linear interpolation down the rows (ends held); only at
    ``rows`` (zero elsewhere) when given."""
    k = np.arange(len(x), dtype=float)
    at = k if rows is None else rows.astype(float)
    cols = [np.interp(at - samples, k, x[:, j]) for j in range(x.shape[1])]
    if rows is None:
        return np.column_stack(cols)
    out = np.zeros_like(x)
    out[rows] = np.column_stack(cols)
    return out


class Candidate:
    name = ""
    n_params = 0
    input_side = False  # acts on the car's motion (so on P0's acceleration too)

    def fit(self, prob: Problem, mask: np.ndarray) -> Fit:
        raise NotImplementedError

    def redo(self, prob: Problem, params: dict) -> np.ndarray:
        """The change of a fit's parameters again, with the problem's linear twin."""
        raise NotImplementedError

    def motion_change(self, prob: Problem, params: dict) -> np.ndarray | None:
        """The change (n, nx) of the car's states that a fit's parameters make, where an
        effect that acts on the motion needs it (a cubic spring or friction is felt on
        the motion as it is, not as the twin predicts it); None where it is not known."""
        return None

    def transform(self, prob: Problem, params: dict):
        """For an effect of the cabin IMU itself: how it reads any change of the motion
        (a callable on (n, 6) changes); None for effects on the car."""
        return None

    def signature(self, prob: Problem, fit: Fit) -> list[str]:
        """What the fitted parameters say, in words."""
        return []
