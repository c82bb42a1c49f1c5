"""PNG plot of a comfort report: weighted signals, boundaries and A95 lines."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from twin.errors import InputError


def plot_report(report, path: str | Path) -> Path:
    """Write the weighted x, y, z signals with the evaluation windows and +-A95/2 lines.

    The A95 lines are drawn at +-A95/2 (half the peak-to-peak value) so that a
    symmetric vibration touching them has that peak-to-peak value.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    path = Path(path)
    t = report.t0_s + np.arange(len(report.weighted["z"])) / report.fs_hz
    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(10, 7))
    bounds = report.motion.boundaries if report.motion else None
    for ax, axis in zip(axes, ("x", "y", "z"), strict=True):
        a = report.axes[axis]
        ax.plot(t, report.weighted[axis], lw=0.6)
        ax.axvspan(*a.window_s, color="0.9", zorder=0)
        half = a.vibration.a95_pkpk / 2
        if np.isfinite(half):
            for s in (1, -1):
                ax.axhline(s * half, color="C3", ls="--", lw=0.8)
        if bounds:
            for tb in (bounds.travel_start_s, bounds.travel_stop_s):
                ax.axvline(tb, color="k", lw=0.8)
        ax.set_ylabel(f"{axis} ({a.weighting}), m/s²")
        ax.set_title(f"{axis}: max pk-pk {a.vibration.max_pkpk:.4f}, "
                     f"A95 {a.vibration.a95_pkpk:.4f} m/s²", fontsize=9)
    axes[-1].set_xlabel("t, s")
    fig.tight_layout()
    try:
        fig.savefig(path, dpi=100)
    except OSError as exc:
        raise InputError(f"{path}: cannot write plot ({exc.strerror})") from None
    finally:
        plt.close(fig)
    return path
