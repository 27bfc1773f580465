"""CSV dump of a setpoint table: one line per row, repr-exact floats.

Header ``t,x,y,theta,vx,vy,omega,vx_body,vy_body,w0,...,w{n-1}``; SI units
(s, m, rad, m/s, rad/s), world-frame velocities plus the body-frame ones,
wheel speeds in rad/s at the wheel (before directions and gear ratio).
"""

from __future__ import annotations

import numpy as np

from .table import STATE_ARRAYS, SetpointTable


def csv_header(n_wheels: int) -> str:
    """The header line (without newline) for ``n_wheels`` wheel columns."""
    return ",".join([*STATE_ARRAYS, *(f"w{i}" for i in range(n_wheels))])


def table_csv(table: SetpointTable) -> str:
    """The whole table as CSV text, ``\\n`` line ends, floats written with ``repr``."""
    columns = [getattr(table, attr) for attr in STATE_ARRAYS.values()]
    block = np.column_stack([*columns, table.wheel_radps]).tolist()
    lines = [csv_header(table.n_wheels)]
    lines.extend(",".join(map(repr, row)) for row in block)
    return "\n".join(lines) + "\n"
