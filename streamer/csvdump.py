"""CSV dump of a setpoint table: one line per row, repr-exact floats.

The first line is a comment saying the units, ``# units: ...``; the second is the header
``t,x,y,theta,vx,vy,omega,vx_body,vy_body,w0,...,w{n-1}`` (parsers skip the comment with
``comments="#"`` / ``comment="#"``).  SI units (s, m, rad, m/s, rad/s), world-frame velocities
plus the body-frame ones.  The wheel columns are, by ``units``:

* ``si`` (default): rad/s at the wheel, before directions and gear ratio;
* ``lsb``: the motor-side int16 controller units sent on the wire (wheel rad/s x gear_ratio x
  direction / scale, rounded), integers.
"""

from __future__ import annotations

import numpy as np

from .table import STATE_ARRAYS, SetpointTable

CSV_UNITS = ("si", "lsb")
STATE_UNITS = {"t": "s", "x": "m", "y": "m", "theta": "rad", "vx": "m/s", "vy": "m/s",
               "omega": "rad/s", "vx_body": "m/s", "vy_body": "m/s"}


def csv_header(n_wheels: int) -> str:
    """The header line (without newline) for ``n_wheels`` wheel columns."""
    return ",".join([*STATE_ARRAYS, *(f"w{i}" for i in range(n_wheels))])


def csv_units_line(table: SetpointTable, units: str = "si") -> str:
    """The ``# units: ...`` comment line (without newline) for ``table`` dumped in ``units``."""
    wheels = f"w0..w{table.n_wheels - 1}"
    if units == "lsb":
        robot = table.robot
        wheel_text = (f"{wheels} LSB motor side (int16 as sent: rad/s at the wheel x gear_ratio "
                      f"{robot.gear_ratio:g} x directions {list(robot.directions)} / scale "
                      f"{table.scale_radps_per_lsb:g} rad/s per LSB)")
    elif units == "si":
        wheel_text = f"{wheels} rad/s at the wheel (before gear_ratio and directions)"
    else:
        raise ValueError(f"units must be one of {CSV_UNITS}, not {units!r}")
    states = ", ".join(f"{name} {unit}" for name, unit in STATE_UNITS.items())
    return f"# units: {states}, {wheel_text}"


def table_csv(table: SetpointTable, units: str = "si") -> str:
    """The whole table as CSV text, ``\\n`` line ends, floats written with ``repr``."""
    head = csv_units_line(table, units)
    columns = [getattr(table, attr) for attr in STATE_ARRAYS.values()]
    states = np.column_stack(columns).tolist()
    wheels = (table.payload_lsb() if units == "lsb" else table.wheel_radps).tolist()
    lines = [head, csv_header(table.n_wheels)]
    lines.extend(",".join(map(repr, state + wheel)) for state, wheel in zip(states, wheels))
    return "\n".join(lines) + "\n"
