"""Bode plot of measured responses (with +-2 standard errors) and the fitted model:
magnitude, unwrapped phase and coherence over a logarithmic frequency axis."""

from __future__ import annotations

import numpy as np


def bode(responses, path, result=None) -> None:
    """Write a PNG: magnitude, phase and coherence per experiment and cabin IMU axis.

    The measured phase is the response's own unwrapped phase
    (:attr:`twin.ident.correlation.Response.phase_rad`); the fitted model's phase is
    unwrapped along its grid and moved by whole turns onto the measured one at the
    first step. The coherence panel shows gamma^2 of each step (0..1,
    :func:`twin.ident.correlation.coherence`). The fitted model is drawn over a fine
    grid when the experiment had only its active force as input; with the idle force
    or the sledge's motion as measured inputs (known at the steps only) it is drawn
    through its prediction at the steps.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    fig, axes = plt.subplots(3, len(responses), figsize=(6 * len(responses), 9),
                             squeeze=False, sharex="col",
                             gridspec_kw={"height_ratios": [3, 2, 1.2]})
    for col, r in enumerate(responses):
        fine = np.geomspace(r.f_hz.min(), r.f_hz.max(), 600)
        H = None
        if result is not None and result.model is not None:
            if r.idle is None and r.sledge_imu is None:
                H = result.model.frf(result.c, result.d, fine)[:, :, r.actuator - 1]
            else:
                fine = r.f_hz
                H = result.model.predict(result.c, result.d, r.f_hz, *result.model.drive(r))
        phase = np.degrees(r.phase_rad)
        for k, ch in enumerate(r.channels):
            mag = np.abs(r.G[:, k])
            line = axes[0, col].errorbar(r.f_hz, mag, yerr=2 * r.stderr[:, k], fmt="o", ms=3,
                                         label=f"{ch} measured")
            color = line[0].get_color()
            axes[1, col].plot(r.f_hz, phase[:, k], "o", ms=3, color=color)
            if r.coherence is not None:
                axes[2, col].plot(r.f_hz, r.coherence[:, k], "o-", ms=3, lw=0.8, color=color)
            if H is not None:
                axes[0, col].plot(fine, np.abs(H[:, k]), "-", color=color,
                                  label=f"{ch} fitted")
                axes[1, col].plot(fine, _onto(np.degrees(np.unwrap(np.angle(H[:, k]))),
                                              fine, r.f_hz, phase[:, k]), "-", color=color)
        axes[0, col].set_yscale("log")
        axes[0, col].set_title(f"experiment {r.experiment}: f{r.actuator} "
                               f"({r.amplitude_N:.4g} N) -> cabin IMU")
        axes[0, col].set_ylabel("|G| (m/s^2)/N")
        axes[1, col].set_ylabel("phase, unwrapped (deg)")
        axes[2, col].set_ylabel("coherence γ² (-)")
        axes[2, col].set_ylim(0, 1.05)
        axes[2, col].set_xlabel("f (Hz)")
        axes[2, col].set_xscale("log")
        plain = matplotlib.ticker.FuncFormatter(lambda v, _: f"{v:g}")  # 3, 5, 10 Hz
        axes[2, col].xaxis.set_major_formatter(plain)
        axes[2, col].xaxis.set_minor_formatter(plain)
        for ax in axes[:, col]:
            ax.grid(True, which="both", lw=0.3)
        axes[0, col].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _onto(curve_deg, f_curve, f_meas, meas_deg) -> np.ndarray:
    """``curve_deg`` shifted by whole turns so it meets the measured phase at the first
    step (an unwrapped phase is defined up to a multiple of 360 degrees)."""
    ref = np.interp(f_meas[0], f_curve, curve_deg)
    return curve_deg + 360.0 * np.round((meas_deg[0] - ref) / 360.0)
