"""``omnistream plot --feedback FILE.csv -o FIG.png``: the feedback log as one figure.

Per wheel (one row each) the commanded and the measured speed against time, and beside
it the error (measured - commanded); on the right, over all rows, the planned path with
the odometry path over it, start and end marked.  Everything comes from the log alone
(it carries the plan's pose).  matplotlib is imported lazily (Agg), as for ``plot``.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from ..fileio import atomic_output
from ..plot import DPI, pyplot
from .logdata import FeedbackLogData

WIDTH_IN = 16.0
ROW_HEIGHT_IN = 2.4
MIN_HEIGHT_IN = 7.0


def _wheel_panels(ax_speed: Any, ax_error: Any, data: FeedbackLogData, wheel: int,
                  last: bool) -> None:
    t = data.t_s
    ax_speed.plot(t, data.cmd_radps[:, wheel], label="commanded", color="tab:blue", lw=1.2)
    ax_speed.plot(t, data.meas_radps[:, wheel], label="measured", color="tab:orange", lw=1.0)
    ax_speed.set_ylabel(f"w{wheel} rad/s")
    ax_speed.set_title(f"wheel {wheel}: commanded vs measured (rad/s at the wheel)", fontsize=9)
    ax_speed.legend(loc="upper right", fontsize=7)
    error = data.error_radps[:, wheel]
    rms, peak = float(np.sqrt(np.mean(error * error))), float(np.max(np.abs(error)))
    ax_error.plot(t, error, color="tab:red", lw=0.8)
    ax_error.axhline(0.0, color="0.5", lw=0.6)
    ax_error.set_title(f"wheel {wheel} error: rms {rms:.3f}, max {peak:.3f} rad/s", fontsize=9)
    for ax in (ax_speed, ax_error):
        ax.grid(True, alpha=0.3)
        if last:
            ax.set_xlabel("t (s after row 0)")


def _path_panel(ax: Any, data: FeedbackLogData) -> None:
    plan, odo = data.plan, data.odometry
    ax.plot(plan[:, 0], plan[:, 1], color="tab:blue", lw=2.0, label="plan")
    ax.plot(odo[:, 0], odo[:, 1], color="tab:orange", lw=1.2, ls="--", label="odometry")
    ax.plot(plan[0, 0], plan[0, 1], "o", color="tab:green", label="start")
    ax.plot(odo[-1, 0], odo[-1, 1], "x", color="tab:orange", ms=9, label="odometry end")
    ax.plot(plan[-1, 0], plan[-1, 1], "+", color="tab:blue", ms=11, label="plan at the end")
    end_mm = 1e3 * math.hypot(odo[-1, 0] - plan[-1, 0], odo[-1, 1] - plan[-1, 1])
    worst_mm = 1e3 * float(np.max(np.hypot(odo[:, 0] - plan[:, 0], odo[:, 1] - plan[:, 1])))
    ax.set_title(f"path: plan vs odometry (end {end_mm:.1f} mm off, max {worst_mm:.1f} mm)",
                 fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=7)


def feedback_figure(data: FeedbackLogData) -> Any:
    """The figure of ``data``: per wheel a speed panel and an error panel, then the path panel
    (2 n + 1 axes, in that order).  Raises InputError when matplotlib is missing."""
    plt = pyplot()
    n = data.n_wheels
    fig = plt.figure(figsize=(WIDTH_IN, max(MIN_HEIGHT_IN, ROW_HEIGHT_IN * n)))
    try:
        grid = fig.add_gridspec(n, 3, width_ratios=(1.3, 1.0, 1.3))
        first = None
        for wheel in range(n):
            speed = fig.add_subplot(grid[wheel, 0], sharex=first)
            first = first or speed
            _wheel_panels(speed, fig.add_subplot(grid[wheel, 1], sharex=first), data, wheel,
                          last=wheel == n - 1)
        _path_panel(fig.add_subplot(grid[:, 2]), data)
        fig.suptitle(f"{Path(data.source).name}: {data.t_s.size} feedback samples, {n} wheels")
        fig.tight_layout()
    except BaseException:
        plt.close(fig)
        raise
    return fig


def render_feedback(data: FeedbackLogData, path: str | Path) -> Path:
    """Write the figure of ``data`` as PNG to ``path`` (atomically); returns the path.

    Raises InputError when matplotlib is missing, OutputError when the file cannot be written.
    """
    plt = pyplot()
    fig = feedback_figure(data)
    try:
        with atomic_output(path, "wb") as fh:
            fig.savefig(fh, format="png", dpi=DPI)
    finally:
        plt.close(fig)
    return Path(path)
