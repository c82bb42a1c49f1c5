"""What the gap diagnosis misses, as a black box: a low-order linear model of the
residual driven by the measured inputs, reported as its poles (Hz, damping ratio), the
input driving each and the axes it is seen on.

Method: an output-error fit in the time domain with a common denominator,
``y_j = sum_i B_ij(z) / A(z) u_i`` per axis ``j``, ``A`` a product of ``p`` pole pairs,
``B_ij`` of degree ``2 p`` (partial fractions: per pair the input through 1 / A_k and
z^-1 / A_k, plus a direct term). Given the poles the numerators are linear least
squares (variable projection), so only two numbers per pair are searched: a grid in
frequency and damping places a new pair (the earlier ones kept), then all pairs are
refined together by ``scipy.optimize.least_squares`` on the channel-weighted residual.
Each contiguous record of the mask gets its own initial state (the free responses of
the pairs are regressors of that record only): gaps are never bridged.

Why not an H1 estimate and a rational fit: the diagnosis's recordings are stepped sines
on one actuator at a time, so a Welch estimate of the multiple-input FRF exists only at
the step frequencies (S_uu is singular between them) and loses the ring-down after
every step change. The time-domain fit uses steady steps, transients and broadband
input alike.

The order (2, 4, ... ``max_poles``) is chosen by held-out fit: the records are cut into
chunks of at most ``fold_chunk_s``, dealt alternately into two folds (chunks shorter
than a step: with faded steps, a fold without the steps next to a mode cannot place
it). The model fitted on one fold is run through the whole records and scored on the
other's chunks (the state at a held-out chunk comes from the inputs before it, so free
ringing that no input drives earns nothing). One more pair must add ``order_gain`` of
held-out share; if no order explains ``min_explained`` of the weighted residual
energy, no poles are claimed.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np
from scipy import optimize, signal

from twin.errors import InputError
from twin.gap.data import AXES
from twin.gap.settings import load_settings
from twin.interchange import true_runs


@dataclass
class Pole:
    """One pole pair of the black-box model.

    Attributes
    ----------
    f_hz, zeta : float
        Natural frequency (Hz) and damping ratio; ``damping`` says it in words.
    f_rel_se, zeta_rel_se : float
        Their relative standard errors (Gauss-Newton, the residual taken as white: a
        lower bound; a mode far from every excited frequency can be biased beyond it).
    input, axis : str
        The input that drives it most and the axis it is seen on most; ``also_on``:
        other axes holding ``also_axis_share`` of its weighted energy.
    share : float
        Its share of the model's weighted output energy.
    """

    f_hz: float
    zeta: float
    f_rel_se: float
    zeta_rel_se: float
    damping: str
    input: str
    axis: str
    also_on: list[str]
    share: float


@dataclass
class MissingDynamics:
    """The result of :func:`describe_missing`.

    Attributes
    ----------
    order : int
        Number of poles of the model chosen; 0 when none explains the residual.
    poles : list of Pole
        Its pole pairs in the band, largest share first.
    explained : float
        Share of the weighted residual energy explained on data not fitted on.
    explained_excess : float or None
        The same of the energy over the noise floor (``weights`` being 1 / noise
        variance); None when no model is claimed or there is no excess.
    input, axis : str or None
        The model's dominant input and axis.
    band_hz : (float, float)
        The analysis band (Hz).
    seconds : float
        Data used (s).
    held_out : dict
        Held-out share per number of poles tried.
    """

    order: int
    poles: list[Pole]
    explained: float
    explained_excess: float | None
    input: str | None
    axis: str | None
    band_hz: tuple[float, float]
    seconds: float
    held_out: dict[int, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        d = asdict(self)
        d["band_hz"] = [float(b) for b in self.band_hz]
        d["held_out"] = {str(k): float(v) for k, v in self.held_out.items()}
        d["sentence"] = self.sentence()
        return d

    def sentence(self) -> str:
        if self.order == 0:
            return ("no low-order linear model of the inputs explains the residual: it "
                    "is not driven by the measured inputs")
        share = f"the model explains {100 * self.explained:.0f} % of the residual left"
        if not self.poles:
            return (f"the residual follows {self.input}, seen mostly on {self.axis}, "
                    f"with no mode in {self.band_hz[0]:.3g}-{self.band_hz[1]:.3g} Hz; "
                    + share)
        parts = [f"a {p.damping} mode at {p.f_hz:.1f} Hz (zeta {p.zeta:.2g}"
                 + (f" +- {100 * p.zeta_rel_se:.0f} %" if p.zeta_rel_se >= 0.1 else "")
                 + f") driven by {p.input}, seen mostly on {p.axis}"
                 + (f" (and {', '.join(p.also_on)})" if p.also_on else "")
                 for p in self.poles]
        return "; ".join(parts) + "; " + share


@dataclass
class _Record:
    u: np.ndarray  # (nr, m) inputs at the fit rate, scaled to unit rms
    y: np.ndarray  # (nr, 6) residual at the fit rate


def describe_missing(inputs, input_names, residual, weights, fs_hz, mask, band_hz,
                     settings=None) -> MissingDynamics:
    """Describe the residual left unexplained as a low-order linear model of the inputs.

    Parameters
    ----------
    inputs : (n, m) array
        Measured inputs band-passed to the analysis band (forces in N, accelerations
        in m/s^2).
    input_names : sequence of m str
        Their names (e.g. ``("f1", "f2")``).
    residual : (n, 6) array
        Band-passed residual measured - predicted of the cabin IMU, in the order of
        :data:`twin.gap.data.AXES` (m/s^2, rad/s).
    weights : (6,) array
        1 / noise variance per channel (1 / (m/s^2)^2, 1 / (rad/s)^2).
    fs_hz : float
        Sample rate (Hz).
    mask : (n,) bool array
        Samples to use; each contiguous run of True is a separate record.
    band_hz : (float, float)
        The analysis band (Hz); poles outside it are not reported.
    settings : dict, optional
        Keys of ``config/gap.toml [blackbox]`` to override.

    Returns
    -------
    MissingDynamics
    """
    cfg = _settings(settings)
    u, y, w, fs, mask, band, names = _check(inputs, input_names, residual, weights,
                                            fs_hz, mask, band_hz)
    fs_fit = fs / max(1, int(fs / (cfg["fit_rate_per_f_hi"] * band[1])))
    records = _records(u, y, mask, round(fs / fs_fit), round(cfg["min_record_s"] * fs))
    seconds = sum(len(r.y) for r in records) / fs_fit
    chunks = _chunks(records, max(8, round(cfg["fold_chunk_s"] * fs_fit)))
    if len(chunks) < 2:
        raise InputError(f"black box: the mask holds {seconds:.3g} s in records of at "
                         f"least {cfg['min_record_s']:g} s; it needs two of them")
    f_range = (band[0] / cfg["search_margin"],
               min(band[1] * cfg["search_margin"], 0.45 * fs_fit))
    grid = np.exp(np.arange(*np.log(f_range), np.log1p(cfg["grid_step_rel"])))
    held = _held_out_shares(records, chunks, w, grid, f_range, fs_fit, cfg)
    order = _choose_order(held, cfg)
    out = MissingDynamics(0, [], max(max(v[0] for v in held.values()), 0.0), None, None,
                          None, band, seconds, {2 * k: v[0] for k, v in held.items()})
    if order == 0:
        return out
    modes: list[complex] = []
    for _ in range(order):
        modes = _add_mode(records, w, grid, f_range, fs_fit, modes, cfg)
    energy = _contributions(records, modes, _solve(records, modes, w)[0], w)
    out.order, out.explained, out.explained_excess = 2 * order, *held[order]
    out.input = names[int(np.argmax(energy.sum(axis=(0, 2))))]
    out.axis = AXES[int(np.argmax(energy.sum(axis=(0, 1))))]
    se = _rel_errors(records, modes, w, fs_fit)
    out.poles = _poles(modes, se, energy, fs_fit, band, names, cfg)
    return out


def _poles(modes, se, energy, fs_fit, band, names, cfg) -> list[Pole]:
    """The pole pairs in the band holding ``min_pole_share`` of the model's energy
    (``energy``: (p + 1, m, 6), see :func:`_contributions`), largest share first."""
    total = energy.sum()
    out = []
    for z, (f_se, zeta_se), e in zip(modes, se, energy[1:], strict=True):
        f, zeta = _pole(z, fs_fit)
        share = float(e.sum() / total) if total > 0 else 0.0
        if not band[0] <= f <= band[1] or share < cfg["min_pole_share"]:
            continue
        by_axis = e.sum(axis=0) / e.sum()
        top = int(np.argmax(by_axis))
        also = [AXES[j] for j in np.argsort(by_axis)[::-1]
                if j != top and by_axis[j] >= cfg["also_axis_share"]]
        damping = "lightly damped" if zeta < cfg["light_zeta"] else \
            "heavily damped" if zeta > cfg["heavy_zeta"] else "damped"
        out.append(Pole(f, zeta, float(f_se), float(zeta_se), damping,
                        names[int(np.argmax(e.sum(axis=1)))], AXES[top], also, share))
    return sorted(out, key=lambda p: -p.share)


def _settings(settings: dict | None) -> dict:
    """``config/gap.toml [blackbox]`` with ``settings`` over it (known keys only)."""
    base = load_settings()["blackbox"]
    unknown = sorted(set(settings or {}) - set(base))
    if unknown:
        raise InputError(f"black box settings: unknown key(s) {', '.join(unknown)} "
                         f"(known: {', '.join(base)})")
    return {**base, **(settings or {})}


def _check(inputs, input_names, residual, weights, fs_hz, mask, band_hz):
    u = np.asarray(inputs, float)
    y = np.asarray(residual, float)
    if u.ndim != 2 or u.shape[1] < 1:
        raise InputError(f"black box: inputs must be (n, m) with m >= 1, got shape {u.shape}")
    n, m = u.shape
    names = [str(s) for s in input_names]
    if len(names) != m or len(set(names)) != m:
        raise InputError(f"black box: input_names must be {m} distinct names, got {names}")
    if y.shape != (n, len(AXES)):
        raise InputError(f"black box: residual must be ({n}, {len(AXES)}) like the "
                         f"inputs' rows and the axes {', '.join(AXES)}, got {y.shape}")
    w = np.asarray(weights, float)
    if w.shape != (len(AXES),) or not np.all(np.isfinite(w) & (w > 0)):
        raise InputError(f"black box: weights must be {len(AXES)} positive finite "
                         f"numbers (1 / noise variance), got {np.asarray(weights)}")
    fs = float(fs_hz)
    if not np.isfinite(fs) or fs <= 0:
        raise InputError(f"black box: fs_hz must be positive, got {fs_hz}")
    mk = np.asarray(mask)
    if mk.shape != (n,) or mk.dtype != bool:
        raise InputError(f"black box: mask must be ({n},) bool, got {mk.shape} {mk.dtype}")
    if not mk.any():
        raise InputError("black box: the mask selects no samples")
    band = tuple(float(b) for b in band_hz)
    if len(band) != 2 or not 0 < band[0] < band[1] < fs / 2:
        raise InputError(f"black box: band_hz must be (f_lo, f_hi) with 0 < f_lo < f_hi "
                         f"< fs / 2 = {fs / 2:g} Hz, got {band_hz}")
    for label, x in (("inputs", u), ("residual", y)):
        if not np.isfinite(x[mk]).all():
            raise InputError(f"black box: {label} hold NaN or inf at samples the mask "
                             f"selects")
    return u, y, w, fs, mk, band, names


def _records(u, y, mask, q, min_len) -> list[_Record]:
    """The mask's runs of at least ``min_len`` samples, at every ``q``-th sample, the
    inputs scaled to unit rms over them (so the regressors are alike in size)."""
    runs = [(a, b) for a, b in zip(*true_runs(mask), strict=True) if b - a >= min_len]
    if not runs:
        raise InputError(f"black box: the mask has no record of at least {min_len} samples")
    rms = np.sqrt(np.mean(np.concatenate([u[a:b] for a, b in runs]) ** 2, axis=0))
    scale = np.where(rms > 0, rms, 1.0)
    return [_Record(u[a:b:q] / scale, y[a:b:q]) for a, b in runs]


def _chunks(records: list[_Record], size: int) -> list[tuple[int, int, int]]:
    """(record, start, stop) of each record cut into equal chunks of at most ``size``
    samples."""
    out = []
    for i, r in enumerate(records):
        edges = np.linspace(0, len(r.y), max(1, -(-len(r.y) // size)) + 1).astype(int)
        out += [(i, a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b - a > 4]
    return out


def _z(f_hz: float, zeta: float, fs_fit: float) -> complex:
    w = 2 * np.pi * f_hz
    return complex(np.exp(w * complex(-zeta, np.sqrt(1 - zeta ** 2)) / fs_fit))


def _pole(z: complex, fs_fit: float) -> tuple[float, float]:
    s = np.log(z) * fs_fit
    return float(abs(s) / (2 * np.pi)), float(-s.real / abs(s))


def _mode_columns(r: _Record, z: complex) -> tuple[np.ndarray, np.ndarray]:
    """One pole pair's regressors of a record: the inputs through 1 / A(z) and
    z^-1 / A(z) (nr, 2 m), and its two free responses (nr, 2)."""
    m = r.u.shape[1]
    x = np.zeros((len(r.y), m + 1))
    x[:, :m] = r.u
    x[0, m] = 1.0  # an impulse: the free response
    x = signal.lfilter([1.0], [1.0, -2 * z.real, abs(z) ** 2], x, axis=0)
    xs = np.vstack([np.zeros((1, m + 1)), x[:-1]])
    return np.hstack([x[:, :m], xs[:, :m]]), np.column_stack([x[:, m], xs[:, m]])


def _regressors(records, modes) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per record the input regressors (nr, m (2 p + 1)): the inputs, then per pole pair
    its :func:`_mode_columns`; and the initial-state regressors (nr, 2 p)."""
    out = []
    for r in records:
        parts = [_mode_columns(r, z) for z in modes]
        out.append((np.hstack([r.u] + [p[0] for p in parts]),
                    np.hstack([np.zeros((len(r.y), 0))] + [p[1] for p in parts])))
    return out


def _lsq(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """Least squares ``A x = B`` by the normal equations of the unit-norm columns (a
    tiny ridge for columns that are nearly alike): far cheaper than an SVD here."""
    norm = np.linalg.norm(A, axis=0)
    norm[norm == 0] = 1.0
    An = A / norm
    G = An.T @ An
    G[np.diag_indices_from(G)] += 1e-10
    return np.linalg.solve(G, An.T @ B) / norm[:, None]


def _solve(records, modes, w) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares numerators (columns, 6) given the poles, each record's initial
    state taken out, and the weighted error left (flattened)."""
    parts = [(Phi - Psi @ _lsq(Psi, Phi), r.y - Psi @ _lsq(Psi, r.y))
             for r, (Phi, Psi) in zip(records, _regressors(records, modes), strict=True)]
    Phi, Y = np.vstack([p[0] for p in parts]), np.vstack([p[1] for p in parts])
    theta = _lsq(Phi, Y)
    return theta, ((Y - Phi @ theta) * np.sqrt(w)).ravel()


def _refine(records, w, modes, f_range, fs_fit, cfg) -> list[complex]:
    """All pole pairs refined together (log frequency, log damping)."""
    x0 = np.array([v for z in modes for v in np.log(_pole(z, fs_fit))])
    lo = np.tile(np.log([f_range[0], cfg["zeta_min"]]), len(modes))
    hi = np.tile(np.log([f_range[1], cfg["zeta_max"]]), len(modes))
    x0 = np.clip(x0, lo + 1e-9, hi - 1e-9)

    def modes_of(x):
        return [_z(np.exp(a), np.exp(b), fs_fit) for a, b in x.reshape(-1, 2)]

    sol = optimize.least_squares(lambda x: _solve(records, modes_of(x), w)[1], x0,
                                 bounds=(lo, hi), max_nfev=cfg["max_nfev"],
                                 diff_step=1e-4, ftol=1e-6, xtol=1e-6)
    return modes_of(sol.x)


def _rel_errors(records, modes, w, fs_fit, h=1e-4) -> np.ndarray:
    """(p, 2) relative standard errors of each pair's frequency and damping: the
    Gauss-Newton covariance of the log parameters from a forward-difference Jacobian."""
    x = np.log([_pole(z, fs_fit) for z in modes]).ravel()

    def err(x):
        return _solve(records, [_z(*np.exp(v), fs_fit) for v in x.reshape(-1, 2)], w)

    theta, r0 = err(x)
    J = np.column_stack([(err(x + h * np.eye(len(x))[k])[1] - r0) / h
                         for k in range(len(x))])
    s2 = float(r0 @ r0) / max(len(r0) - theta.size - len(x), 1)
    cov = s2 * np.linalg.pinv(J.T @ J)
    return np.sqrt(np.maximum(np.diag(cov), 0.0)).reshape(-1, 2)


def _grid_costs(records, w, modes, trials, stride) -> np.ndarray:
    """Per trial pair added to ``modes``: the weighted error the least-squares
    numerators leave, from the normal equations on every ``stride``-th row, initial
    states left in (a quick measure to rank a grid by)."""
    Pb = np.vstack([Phi[::stride] for Phi, _ in _regressors(records, modes)])
    Y = np.vstack([r.y[::stride] for r in records])
    Gbb, Bb, yy = Pb.T @ Pb, Pb.T @ Y, (Y ** 2).sum(axis=0)
    costs = np.empty(len(trials))
    for t, z in enumerate(trials):
        Pn = np.vstack([_mode_columns(r, z)[0][::stride] for r in records])
        Gnb = Pn.T @ Pb
        G = np.block([[Gbb, Gnb.T], [Gnb, Pn.T @ Pn]])
        B = np.vstack([Bb, Pn.T @ Y])
        d = np.sqrt(np.maximum(np.diag(G), 1e-300))
        Gs = G / np.outer(d, d) + 1e-10 * np.eye(len(d))
        Bs = B / d[:, None]
        costs[t] = float((w * (yy - (Bs * np.linalg.solve(Gs, Bs)).sum(axis=0))).sum())
    return costs


def _add_mode(records, w, grid, f_range, fs_fit, modes, cfg) -> list[complex]:
    """``modes`` and the grid's best pair added to them, all refined together."""
    trials = [_z(f, zeta, fs_fit) for f in grid for zeta in cfg["grid_zetas"]]
    costs = _grid_costs(records, w, modes, trials, cfg["grid_stride"])
    return _refine(records, w, modes + [trials[int(np.argmin(costs))]], f_range, fs_fit,
                   cfg)


def _held_out_energy(records, rows, modes, theta, w) -> np.ndarray:
    """Weighted energy of the residual on the held-out ``rows`` (a bool array per
    record) before and after the model run through each whole record (the inputs of
    the rows fitted on are known too), its initial state fitted on the rows before the
    first held out (none if it is held out); and the number of rows."""
    out = np.zeros(3)
    for r, test, (Phi, Psi) in zip(records, rows, _regressors(records, modes), strict=True):
        e = r.y - Phi @ theta
        k0 = int(np.argmax(test))  # the rows before the first held out fix the state
        if k0 > 0:
            e = e - Psi @ _lsq(Psi[:k0], e[:k0])
        out += [(r.y[test] ** 2 * w).sum(), (e[test] ** 2 * w).sum(), test.sum()]
    return out


def _held_out_shares(records, chunks, w, grid, f_range, fs_fit, cfg
                     ) -> dict[int, tuple[float, float | None]]:
    """Per number of pole pairs: the share of the weighted energy, and of its excess over
    the floor (1 per channel and sample), explained on the chunks not fitted on (the
    chunks dealt alternately into two folds)."""
    folds, rows = [], []
    for k in range(2):
        folds.append([_Record(records[i].u[a:b], records[i].y[a:b])
                      for i, a, b in chunks[k::2]])
        rows.append([np.zeros(len(r.y), dtype=bool) for r in records])
        for i, a, b in chunks[1 - k::2]:
            rows[k][i][a:b] = True
    modes: list[list[complex]] = [[], []]
    out: dict[int, tuple[float, float | None]] = {}
    for p in range(1, max(1, cfg["max_poles"] // 2) + 1):
        sums = np.zeros(3)
        for k in range(2):
            modes[k] = _add_mode(folds[k], w, grid, f_range, fs_fit, modes[k], cfg)
            theta = _solve(folds[k], modes[k], w)[0]
            sums += _held_out_energy(records, rows[k], modes[k], theta, w)
        before, after, n = sums
        excess = before - len(w) * n
        out[p] = (float(1.0 - after / before) if before > 0 else 0.0,
                  float((before - after) / excess) if excess > 0 else None)
        if p > 1 and out[p][0] < max(v[0] for q, v in out.items() if q < p) \
                + cfg["order_gain"]:
            break  # one more pair did not pay: nor will the next, most likely
    return out


def _choose_order(held: dict[int, tuple], cfg: dict) -> int:
    """The fewest pole pairs within ``order_gain`` of the best held-out share; 0 when
    none explains ``min_explained``."""
    best = max(v[0] for v in held.values())
    if best < cfg["min_explained"]:
        return 0
    return min(p for p, v in held.items() if v[0] >= best - cfg["order_gain"])


def _contributions(records, modes, theta, w) -> np.ndarray:
    """(p + 1, m, 6) weighted energy of the model's output from the direct term (row 0)
    and each pole pair, per input and axis."""
    m = records[0].u.shape[1]
    out = np.zeros((len(modes) + 1, m, len(w)))
    for Phi, _ in _regressors(records, modes):
        for i in range(m):
            for k in range(len(modes) + 1):
                cols = [i] if k == 0 else [m * (2 * k - 1) + i, m * 2 * k + i]
                out[k, i] += ((Phi[:, cols] @ theta[cols]) ** 2 * w).sum(axis=0)
    return out
