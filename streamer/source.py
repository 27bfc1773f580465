"""Where a stream's table comes from: a mission planned in memory, or a table file.

A mission (``.toml``) is planned at the ``--rate`` asked for (or its own ``[stream]
rate_hz``); a finished table (``.npz``) is streamed at its own rate and a different
``--rate`` is refused, since resampling a table would change what was checked
against the limits.  Either way a table that asks a motor for more than the robot's
limits is bad input.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping

from .errors import InputError
from .fileio import check_input
from .mission import StreamConfig, load_mission

if TYPE_CHECKING:
    from .table import SetpointTable


def load_source(path: str, *, rate_hz: float | None, protocol: str | None,
                base_id: int | None, plan_options: dict[str, Any] | None = None,
                on_warning: Callable[[str], None] | None = None
                ) -> tuple[SetpointTable, StreamConfig]:
    """A SetpointTable and the stream settings for ``path`` (.toml mission or .npz table).

    A mission is planned with ``build_table(**plan_options)``; each planning warning
    (an overshooting posture planned on request) goes to ``on_warning``.  ``protocol``
    overrides the source's: with the mission's ``[stream.<protocol>]`` table, else that
    protocol's defaults (a table carries its own protocol's settings only).

    Raises ``MissionError``/``PlanningError``/``TableError``/``InputError`` (exit 2).
    """
    from . import table as table_module, tablebuild
    check_input(path, "mission or table")
    tables: Mapping[str, Any]  # the mission's [stream.<name>] tables, for a --protocol override
    suffix = Path(path).suffix.lower()
    if suffix == ".toml":
        mission = load_mission(path)
        table, report = tablebuild.build_table(mission, rate_hz=rate_hz, **(plan_options or {}))
        for line in report.posture_warnings:
            if on_warning is not None:
                on_warning(line)
        stream, tables = mission.stream, mission.protocols
    elif suffix == ".npz":
        table = table_module.SetpointTable.load(path)
        if rate_hz is not None and abs(rate_hz - table.rate_hz) > 1e-9 * table.rate_hz:
            raise InputError(f"the table was built at {table.rate_hz:g} Hz, not {rate_hz:g} Hz",
                             source=path, field="{rate}",
                             fix=f"drop {{rate}}, or re-plan: omnistream plan MISSION.toml --rate {rate_hz:g}")
        stream, tables = table.stream, {}
    else:
        raise InputError("is neither a mission (.toml) nor a setpoint table (.npz)", source=path,
                         fix="give a MISSION.toml or a TABLE.npz from omnistream plan")
    _refuse_limit_violations(table, path)
    overrides: dict[str, Any] = {"rate_hz": table.rate_hz}
    if base_id is not None:
        overrides["base_id"] = base_id
    if protocol is not None:  # its [stream.<protocol>] table of the mission, else its defaults
        stream = stream.with_protocol(protocol, tables)
    return table, dataclasses.replace(stream, **overrides)


def _refuse_limit_violations(table: SetpointTable, path: str) -> None:
    """Motors must never be asked for more than the robot's limits: such a table is bad input."""
    from .limits import check_limits
    check = check_limits(table.t_s, table.wheel_radps, table.segment, table.rate_hz, table.robot)
    if not check.ok:
        first = check.violations[0]
        more = f" (and {len(check.violations) - 1} more)" if len(check.violations) > 1 else ""
        raise InputError(f"{first.describe()}{more}; refusing to stream it", source=path,
                         field="robot.max_wheel_speed" if first.quantity == "speed"
                         else "robot.max_wheel_accel",
                         fix="set [path] scale_time = true and re-plan, or lower the waypoint speeds")
