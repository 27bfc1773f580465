"""The paper's figures from a mission or a table (``omnistream plot``; extra ``plot``).

Path with waypoints and control polygons (paper Fig. 2/4/8), heading and
curvature 1/R (Fig. 3 shows the radius; its reciprocal stays finite on the
straights), speed, distance and acceleration (Fig. 5-6), posture and angular
velocity (Fig. 7), and the wheel speeds and accelerations against the robot's
limits.  Waypoints are numbered from 0, as in every message; the time panels mark
the segment boundaries with those numbers.  Wheel panels are scaled to the data,
the limit drawn as a line (or named in the corner when it lies far off the
scale).  matplotlib is imported lazily with the Agg backend, so ``import
streamer`` never needs it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .errors import InputError
from .fileio import atomic_output
from .limits import wheel_accel_radps2
from .mission import Mission
from .table import SetpointTable
from .tablebuild import build_table

EXTRA_HINT = "pip install 'omnistream[plot]'"
COMBINED_SIZE_IN = (15.0, 13.0)
SPLIT_SIZE_IN = (8.0, 6.0)
DPI = 100
LIMIT_IN_VIEW = 2.0  # a limit up to this many times the peak is inside the wheel panel's scale


@dataclass(frozen=True, eq=False)
class PlotData:
    """Everything the figures show, in SI units, one entry per table row."""

    title: str
    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    theta_rad: np.ndarray
    omega_radps: np.ndarray
    s_m: np.ndarray
    speed_mps: np.ndarray
    accel_mps2: np.ndarray
    heading_rad: np.ndarray          # NaN where the robot stands still
    curvature_per_m: np.ndarray      # signed 1/R (> 0 left turn), 0 on straights, NaN at standstill
    wheel_radps: np.ndarray          # (rows, n)
    wheel_accel_radps2: np.ndarray   # (rows, n)
    max_wheel_speed_radps: float
    max_wheel_accel_radps2: float
    waypoints_m: np.ndarray          # (k, 2)
    control_polygons_m: tuple[np.ndarray, ...]  # (4, 2) each
    boundaries_s: np.ndarray = field(default_factory=lambda: np.zeros(0))  # waypoint j at t[j]
    report: Any = None                           # the PlanReport of a planned mission


def data_from_mission(mission: Mission, rate_hz: float | None = None, *,
                      scale_time: bool | None = None, **plan_options: Any) -> PlotData:
    """Plan and tabulate ``mission`` as ``build_table`` does (``scale_time`` default: the
    mission's; violations are shown, not raised); raises PlanningError."""
    table, report = build_table(mission, rate_hz=rate_hz, scale_time=scale_time, **plan_options)
    samples = report.trajectory.sample(table.t_s)
    with np.errstate(divide="ignore"):
        kappa = 1.0 / samples.curvature_radius_m  # the radius is inf on a straight: 1/R = 0
    moving = samples.speed_mps > 1e-9
    segments = report.trajectory.segments
    stretched = (f", time stretched x{report.duration_s / report.unscaled_duration_s:.3f} "
                 "(--scale-time)" if report.stretched else "")
    return _data(table, f"{Path(mission.source).name}: {len(mission.waypoints)} waypoints "
                        f"(0..{len(mission.waypoints) - 1}), {mission.robot.kind}, "
                        f"speed {mission.path.speed}, T = {report.duration_s:.3f} s{stretched}",
                 s_m=samples.s_m, speed_mps=samples.speed_mps, accel_mps2=samples.accel_mps2,
                 heading_rad=np.where(moving, samples.heading_rad, np.nan),
                 curvature_per_m=np.where(moving, kappa, np.nan),
                 waypoints_m=np.array([(w.x_m, w.y_m) for w in mission.waypoints]),
                 control_polygons_m=tuple(np.asarray(s.control_points_m) for s in segments),
                 boundaries_s=np.array([s.t0_s for s in segments] + [report.duration_s]),
                 report=report)


def data_from_table(table: SetpointTable, name: str) -> PlotData:
    """Derive speed, heading and curvature from a table's velocities (finite differences)."""
    speed = np.hypot(table.vx_mps, table.vy_mps)
    ax, ay = (np.gradient(v, table.period_s) if table.rows > 1 else np.zeros(table.rows)
              for v in (table.vx_mps, table.vy_mps))
    moving = speed > 1e-6
    cross = table.vx_mps * ay - table.vy_mps * ax
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.where(moving, cross / speed**3, np.nan)
        accel = np.where(moving, (table.vx_mps * ax + table.vy_mps * ay) / speed, 0.0)
    s_m = np.concatenate([[0.0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * table.period_s)])
    polygons = tuple(np.array(s.control_points_m) for s in table.segments)
    if polygons:
        waypoints = np.vstack([polygons[0][0]] + [p[3] for p in polygons])
        boundaries = np.array([s.t0_s for s in table.segments] + [table.planned_duration_s])
    else:  # an old or synthetic table: the rows where the segment index changes
        edges = np.flatnonzero(np.diff(table.segment)) + 1
        rows = np.concatenate([[0], edges, [table.rows - 1]])
        waypoints = np.column_stack([table.x_m[rows], table.y_m[rows]])
        boundaries = table.t_s[rows]
    return _data(table, f"{Path(name).name}: {table.rows} rows at {table.rate_hz:g} Hz, "
                        f"{table.robot.kind}", s_m=s_m, speed_mps=speed, accel_mps2=accel,
                 heading_rad=np.where(moving, np.arctan2(table.vy_mps, table.vx_mps), np.nan),
                 curvature_per_m=kappa, waypoints_m=waypoints, control_polygons_m=polygons,
                 boundaries_s=boundaries)


def _data(table: SetpointTable, title: str, **derived: Any) -> PlotData:
    return PlotData(title=title, t_s=table.t_s, x_m=table.x_m, y_m=table.y_m,
                    theta_rad=table.theta_rad, omega_radps=table.omega_radps,
                    wheel_radps=table.wheel_radps,
                    wheel_accel_radps2=wheel_accel_radps2(table.wheel_radps, table.rate_hz),
                    max_wheel_speed_radps=table.robot.max_wheel_speed_radps,
                    max_wheel_accel_radps2=table.robot.max_wheel_accel_radps2, **derived)


# --------------------------------------------------------------------------- panels

def _time_axis(ax: Any, ylabel: str, d: PlotData | None = None) -> None:
    """Label a time panel; with ``d``, mark the waypoint times (segment boundaries)."""
    ax.set_xlabel("t / s")
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)
    if d is None or not d.boundaries_s.size:
        return
    for j, t in enumerate(d.boundaries_s):
        ax.axvline(t, color="0.55", ls=":", lw=0.8)
        # the waypoint number just above the axes, at its time
        ax.annotate(str(j), (t, 1.0), xycoords=("data", "axes fraction"), xytext=(0, 2),
                    textcoords="offset points", ha="center", va="bottom", fontsize="x-small",
                    color="C3")


def panel_path(ax: Any, d: PlotData) -> None:
    """Fig. 2/4/8: the path, its control polygons, waypoints and posture arrows."""
    for i, poly in enumerate(d.control_polygons_m):
        ax.plot(poly[:, 0], poly[:, 1], "--o", color="0.6", lw=0.8, ms=3,
                label="control polygons" if i == 0 else None)
    ax.plot(d.x_m, d.y_m, color="C0", lw=1.8, label="path")
    ax.plot(d.waypoints_m[:, 0], d.waypoints_m[:, 1], "s", color="C3", ms=6, label="waypoints")
    for i, (x, y) in enumerate(d.waypoints_m):
        ax.annotate(str(i), (x, y), textcoords="offset points", xytext=(5, 5), color="C3")
    step = max(1, len(d.t_s) // 24)
    ax.quiver(d.x_m[::step], d.y_m[::step], np.cos(d.theta_rad[::step]),
              np.sin(d.theta_rad[::step]), color="C2", width=0.003, scale=30,
              label="posture theta")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x / m")
    ax.set_ylabel("y / m")
    ax.set_title("path (Fig. 2/4/8)")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize="small")


def panel_heading(ax: Any, d: PlotData) -> None:
    """Fig. 3 (left): velocity direction alpha, unwrapped, in degrees."""
    heading = d.heading_rad.copy()
    valid = np.isfinite(heading)
    heading[valid] = np.unwrap(heading[valid])
    ax.plot(d.t_s, np.degrees(heading), color="C0")
    ax.set_title("velocity direction (Fig. 3)", pad=12)
    _time_axis(ax, "heading alpha / deg", d)


def panel_curvature(ax: Any, d: PlotData) -> None:
    """Fig. 3 (right) as curvature 1/R: finite everywhere, 0 on a straight (R = inf)."""
    ax.plot(d.t_s, d.curvature_per_m, color="C1")
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.set_title("curvature 1/R (Fig. 3 plots R; 0 = straight)", pad=12)
    _time_axis(ax, "1/R / (1/m), + = left turn", d)


def panel_speed(ax: Any, d: PlotData) -> None:
    """Fig. 6: speed along the path and distance travelled (twin axis)."""
    lines = ax.plot(d.t_s, d.speed_mps, color="C0", label="speed v")
    twin = ax.twinx()
    lines += twin.plot(d.t_s, d.s_m, color="C1", ls="--", label="distance S")
    twin.set_ylabel("S / m")
    ax.set_title("speed and distance (Fig. 6)", pad=12)
    _time_axis(ax, "v / (m/s)", d)
    ax.legend(lines, [ln.get_label() for ln in lines], loc="upper left", fontsize="small")


def panel_accel(ax: Any, d: PlotData) -> None:
    """Fig. 5: acceleration along the path."""
    ax.plot(d.t_s, d.accel_mps2, color="C0")
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.set_title("path acceleration (Fig. 5)", pad=12)
    _time_axis(ax, "a / (m/s^2)", d)


def panel_theta(ax: Any, d: PlotData) -> None:
    """Fig. 7 (left): posture theta."""
    ax.plot(d.t_s, np.degrees(d.theta_rad), color="C2")
    ax.set_title("posture (Fig. 7)", pad=12)
    _time_axis(ax, "theta / deg", d)


def panel_omega(ax: Any, d: PlotData) -> None:
    """Fig. 7 (right): angular velocity ("palstance")."""
    ax.plot(d.t_s, np.degrees(d.omega_radps), color="C2")
    ax.set_title("body angular velocity (Fig. 7)", pad=12)
    _time_axis(ax, "omega / (deg/s)", d)


def _wheel_panel(ax: Any, d: PlotData, values: np.ndarray, limit: float, title: str,
                 ylabel: str) -> None:
    for i in range(values.shape[1]):
        ax.plot(d.t_s, values[:, i], lw=1.0, label=f"w{i}")
    finite = values[np.isfinite(values)]
    peak = float(np.max(np.abs(finite))) if finite.size else 0.0
    # scaled to the data; the limit joins the view when it is near it
    top = max(peak, limit if limit <= LIMIT_IN_VIEW * max(peak, 1e-12) else 0.0, 1e-9) * 1.08
    ax.set_ylim(-top, top)
    share = f"peak {peak:.3g} = {100 * peak / limit:.0f} % of the limit" if limit > 0 else ""
    if limit > top:
        share = f"{share} (limit +-{limit:g}, off this scale)"
    else:
        for sign in (1.0, -1.0):
            ax.axhline(sign * limit, color="C3", ls="--", lw=1.2,
                       label=f"limit +-{limit:g}" if sign > 0 else None)
    ax.set_title(f"{title}\n{share}" if share else title, pad=12, fontsize="medium")
    _time_axis(ax, ylabel, d)
    ax.legend(loc="upper right", fontsize="small", ncol=2)


def panel_wheel_speed(ax: Any, d: PlotData) -> None:
    """Wheel speeds at the wheel against +-max_wheel_speed."""
    _wheel_panel(ax, d, d.wheel_radps, d.max_wheel_speed_radps, "wheel speeds",
                 "wheel speed / (rad/s)")


def panel_wheel_accel(ax: Any, d: PlotData) -> None:
    """Wheel accelerations (finite differences) against +-max_wheel_accel."""
    _wheel_panel(ax, d, d.wheel_accel_radps2, d.max_wheel_accel_radps2, "wheel accelerations",
                 "wheel accel / (rad/s^2)")


Panel = Callable[[Any, PlotData], None]
# --split: one PNG per figure of the paper (plus the wheels), each a row of panels
FIGURES: dict[str, tuple[Panel, ...]] = {
    "path": (panel_path,),
    "heading": (panel_heading, panel_curvature),
    "speed": (panel_accel, panel_speed),
    "posture": (panel_theta, panel_omega),
    "wheels": (panel_wheel_speed, panel_wheel_accel),
}
# combined figure: (panel, grid rows, grid cols) on a 4 x 3 grid
LAYOUT: tuple[tuple[Panel, slice, slice], ...] = (
    (panel_path, slice(0, 2), slice(0, 2)), (panel_heading, slice(0, 1), slice(2, 3)),
    (panel_curvature, slice(1, 2), slice(2, 3)), (panel_speed, slice(2, 3), slice(0, 1)),
    (panel_accel, slice(2, 3), slice(1, 2)), (panel_theta, slice(2, 3), slice(2, 3)),
    (panel_omega, slice(3, 4), slice(0, 1)), (panel_wheel_speed, slice(3, 4), slice(1, 2)),
    (panel_wheel_accel, slice(3, 4), slice(2, 3)),
)


# --------------------------------------------------------------------------- output

def pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend; raises InputError naming the extra if missing."""
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:
        raise InputError("needs matplotlib, which is not installed", source="omnistream plot",
                         fix=EXTRA_HINT) from err
    return plt


def split_paths(path: str | Path) -> dict[str, Path]:
    """Output file per figure for --split: FIG.png -> FIG_path.png, FIG_heading.png, ..."""
    target = Path(path)
    suffix = target.suffix or ".png"
    return {name: target.with_name(f"{target.stem}_{name}{suffix}") for name in FIGURES}


def render(data: PlotData, path: str | Path, *, split: bool = False) -> list[Path]:
    """Write the figures as PNG (atomically) and return the files written.  With ``split``, a
    figure that cannot be written (a full disk) removes the ones this call wrote before it:
    all of them or none."""
    plt = pyplot()
    written: list[Path] = []
    if split:
        try:
            for name, out in split_paths(path).items():
                panels = FIGURES[name]
                fig, axes = plt.subplots(1, len(panels), figsize=(SPLIT_SIZE_IN[0] * len(panels),
                                                                  SPLIT_SIZE_IN[1]), squeeze=False)
                for ax, panel in zip(axes[0], panels):
                    panel(ax, data)
                written.append(_save(plt, fig, data.title, out))
        except BaseException:
            for done in written:
                done.unlink(missing_ok=True)
            raise
        return written
    fig = plt.figure(figsize=COMBINED_SIZE_IN)
    grid = fig.add_gridspec(4, 3)
    for panel, rows, cols in LAYOUT:
        panel(fig.add_subplot(grid[rows, cols]), data)
    return [_save(plt, fig, data.title, Path(path))]


def _save(plt: Any, fig: Any, title: str, path: Path) -> Path:
    try:
        fig.suptitle(title)
        fig.tight_layout()
        with atomic_output(path, "wb") as fh:
            fig.savefig(fh, format="png", dpi=DPI)
    finally:
        plt.close(fig)
    return path

