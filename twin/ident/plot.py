"""Bode plot of measured responses (with +-2 standard errors) and the fitted model."""

from __future__ import annotations

import numpy as np


def bode(responses, path, result=None) -> None:
    """Write a PNG: magnitude and phase per experiment and cabin IMU axis.

    The fitted model is drawn over a fine grid when the experiment had only its active
    force as input; with the idle force or the sledge's motion as measured inputs (known
    at the steps only) it is drawn through its prediction at the steps.
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, len(responses), figsize=(6 * len(responses), 7),
                             squeeze=False, sharex=True)
    for col, r in enumerate(responses):
        fine = np.linspace(r.f_hz.min(), r.f_hz.max(), 600)
        H = None
        if result is not None and result.model is not None:
            if r.idle is None and r.sledge_imu is None:
                H = result.model.frf(result.c, result.d, fine)[:, :, r.actuator - 1]
            else:
                fine = r.f_hz
                H = result.model.predict(result.c, result.d, r.f_hz, *result.model.drive(r))
        for k, ch in enumerate(r.channels):
            mag = np.abs(r.G[:, k])
            line = axes[0, col].errorbar(r.f_hz, mag, yerr=2 * r.stderr[:, k], fmt="o", ms=3,
                                         label=f"{ch} measured")
            axes[1, col].plot(r.f_hz, np.degrees(np.angle(r.G[:, k])), "o", ms=3,
                              color=line[0].get_color())
            if H is not None:
                axes[0, col].plot(fine, np.abs(H[:, k]), "-", color=line[0].get_color(),
                                  label=f"{ch} fitted")
                axes[1, col].plot(fine, np.degrees(np.angle(H[:, k])), "-",
                                  color=line[0].get_color())
        axes[0, col].set_yscale("log")
        axes[0, col].set_title(f"experiment {r.experiment}: f{r.actuator} "
                               f"({r.amplitude_N:.4g} N) -> cabin IMU")
        axes[0, col].set_ylabel("|G| (m/s^2)/N")
        axes[1, col].set_ylabel("phase (deg)")
        axes[1, col].set_xlabel("f (Hz)")
        axes[0, col].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
