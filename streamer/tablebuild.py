"""Build a :class:`SetpointTable` from a mission: plan, tabulate, check limits, stretch time.

:func:`build_table` plans a mission, tabulates it (inverse kinematics) and
checks the wheel limits, stretching time per segment when asked to.
"""

from __future__ import annotations

import functools
from typing import Callable

import numpy as np

from .budget import DEFAULT_MAX_ROWS, RowBudget
from .errors import InternalError, PlanningError
from .kinematics import Kinematics
from .limits import LimitCheck, PlanReport, check_limits, required_time_scale
from .mission import Mission, RobotConfig
from .planner import SegmentPlan, Trajectory, plan_trajectory
from .planner.tablecheck import check_table
from .table import TABLE_COLUMNS, SegmentInfo, SetpointTable

MAX_STRETCH_ROUNDS = 12
STRETCH_MARGIN = 1e-4  # relative headroom so the sampled peaks land inside the limits


def build_table(mission: Mission, *, rate_hz: float | None = None,
                scale_time: bool | None = None, max_rows: int = DEFAULT_MAX_ROWS,
                allow_posture_overshoot: bool = False) -> tuple[SetpointTable, PlanReport]:
    """Plan ``mission``, tabulate it at ``rate_hz`` (default ``[stream] rate_hz``) and check limits.

    With ``scale_time`` (default ``[path] scale_time``) segments that exceed
    ``max_wheel_speed`` / ``max_wheel_accel`` are stretched in time on the same
    path until every segment holds (``speed = "fastest"`` is planned within them: there a
    violation is an :class:`InternalError`).  Violations without stretching are reported
    in the :class:`PlanReport`, not raised.  Raises :class:`PlanningError` for an
    infeasible plan, a degenerate wheel layout, a payload outside int16, or a
    stretch that does not converge; before any row is sampled, for a table of more
    than ``max_rows`` rows or with a segment shorter than one period (see
    :mod:`streamer.budget`).  ``allow_posture_overshoot`` plans an overshooting
    ``paper`` posture as published (``report.posture_warnings`` says where).
    """
    rate = mission.stream.rate_hz if rate_hz is None else float(rate_hz)
    stretch = mission.path.scale_time if scale_time is None else scale_time
    kinematics = _kinematics(mission)
    plan = functools.partial(plan_trajectory, check_durations=RowBudget(rate, max_rows),
                             allow_posture_overshoot=allow_posture_overshoot)
    trajectory = plan(mission)
    unscaled_durations_s = tuple(seg.duration_s for seg in trajectory.segments)
    columns, check = _tabulate(trajectory, kinematics, rate, mission.robot)
    unscaled, time_scale = check, [1.0] * len(trajectory.segments)
    if mission.path.speed == "fastest" and not check.ok:
        # planned within the limits (with headroom for the rows' finite differences): a bug
        raise InternalError(f"the fastest plan of {mission.source} breaks the wheel limits in its "
                            f"table at {rate:g} Hz: {check.violations[0].describe()}")
    if stretch and not check.ok:
        del columns  # before the stretched table is sampled: one table in memory at a time
        stretched_plan = functools.partial(
            plan_trajectory, check_durations=RowBudget(rate, max_rows, stretched=True),
            allow_posture_overshoot=allow_posture_overshoot)
        trajectory, columns, check, time_scale = _stretch(mission, kinematics, rate, check,
                                                          stretched_plan)
    for array in columns.values():
        array.setflags(write=False)  # handed over to the table, which then keeps them uncopied
    table = SetpointTable(
        rate_hz=rate, robot=mission.robot, mission_sha256=mission.sha256,
        scale_radps_per_lsb=mission.stream.scale_radps_per_lsb, **columns,
        segments=tuple(_segment_info(seg, seg.duration_s / before)
                       for seg, before in zip(trajectory.segments, unscaled_durations_s)),
        stream=mission.stream, source=mission.source)
    report = PlanReport(rate_hz=rate, rows=table.rows, duration_s=trajectory.duration_s,
                        unscaled_durations_s=unscaled_durations_s,
                        limits=check, time_scale=tuple(time_scale),
                        unscaled_limits=unscaled if check is not unscaled else None,
                        trajectory=trajectory)
    return table, report


def _kinematics(mission: Mission) -> Kinematics:
    try:
        return Kinematics.from_robot(mission.robot)
    except ValueError as err:
        raise PlanningError(str(err), source=mission.source, field="robot.wheel_angles",
                            fix="spread the wheels so that they can drive x, y and rotation") from err


def _tabulate(trajectory: Trajectory, kinematics: Kinematics, rate_hz: float,
              robot: RobotConfig) -> tuple[dict[str, np.ndarray], LimitCheck]:
    """The table's columns (by SetpointTable attribute, ``wheel_radps`` and ``segment``
    included) and their limit check; only the columns the table keeps are sampled."""
    columns = trajectory.sample_columns(trajectory.times_at_rate_s(rate_hz), TABLE_COLUMNS)
    check_table(trajectory, rate_hz, columns)
    columns["wheel_radps"] = kinematics.inverse(columns["vx_body_mps"], columns["vy_body_mps"],
                                                columns["omega_radps"])
    check = check_limits(columns["t_s"], columns["wheel_radps"], columns["segment"], rate_hz, robot)
    return columns, check


def _stretch(mission: Mission, kinematics: Kinematics, rate_hz: float, check: LimitCheck,
             plan: Callable[..., Trajectory] = plan_trajectory
             ) -> tuple[Trajectory, dict[str, np.ndarray], LimitCheck, list[float]]:
    """Stretch the violating segments until none is left (a few rounds: neighbours interact)."""
    n = len(mission.waypoints) - 1
    time_scale = [1.0] * n
    for _ in range(MAX_STRETCH_ROUNDS):
        need = required_time_scale(check.segments, mission.robot, n, STRETCH_MARGIN)
        time_scale = [k * extra for k, extra in zip(time_scale, need)]
        trajectory = plan(mission, time_scale=time_scale)
        columns, check = _tabulate(trajectory, kinematics, rate_hz, mission.robot)
        if check.ok:
            return trajectory, columns, check, time_scale
    worst = check.violations[0]
    raise PlanningError(f"stretching time did not bring the wheels within limits after "
                        f"{MAX_STRETCH_ROUNDS} rounds ({worst.describe()})", source=mission.source,
                        field="path.scale_time",
                        fix="raise [robot] max_wheel_speed / max_wheel_accel or lower the speeds")


def _segment_info(seg: SegmentPlan, stretch: float) -> SegmentInfo:
    points = tuple((float(x), float(y)) for x, y in np.asarray(seg.control_points_m))
    return SegmentInfo(index=seg.index, t0_s=seg.t0_s, duration_s=seg.duration_s,
                       length_m=seg.length_m, control_points_m=points, time_scale=stretch)
