"""Reading a ``--feedback-log`` file back (for ``omnistream plot --feedback`` and checks).

The file is what ``streamer.feedback.log`` writes: ``#`` comment lines (the first says
the units), the header, then one line per sample.  A last line without its newline is
the one a killed process was writing: it is left out.  Anything else that does not
parse is bad input (exit 2) naming the file and the line.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import InputError
from .log import POSE_COLUMNS, header

FIX = "give the CSV that `omnistream stream --feedback-log FILE.csv` wrote"


@dataclass(frozen=True, eq=False)
class FeedbackLogData:
    """The columns of a feedback log: t (k,), cmd and meas (k, n), odometry and plan (k, 3)."""

    source: str
    t_s: np.ndarray
    cmd_radps: np.ndarray
    meas_radps: np.ndarray
    odometry: np.ndarray   # x m, y m, theta rad
    plan: np.ndarray       # plan_x m, plan_y m, plan_theta rad

    @property
    def n_wheels(self) -> int:
        return int(self.cmd_radps.shape[1])

    @property
    def error_radps(self) -> np.ndarray:
        """measured - commanded, (k, n)."""
        return self.meas_radps - self.cmd_radps


def _wheel_count(names: list[str], source: str, line_no: int) -> int:
    n = sum(1 for name in names if re.fullmatch(r"cmd_w\d+", name))
    if n < 1 or names != header(n):
        raise InputError(f"line {line_no} is not a feedback log header "
                         f"(t,cmd_w0..,meas_w0..,{','.join(POSE_COLUMNS)})", source=source,
                         fix=FIX)
    return n


def _rows(lines: list[str], first: int, width: int, source: str) -> np.ndarray:
    values = []
    for line_no, line in enumerate(lines, start=first):
        if not line or line.startswith("#"):
            continue
        fields = line.split(",")
        try:
            row = [float(f) for f in fields]
        except ValueError:
            row = []
        if len(row) != width:
            raise InputError(f"line {line_no}: expected {width} numbers", source=source, fix=FIX)
        values.append(row)
    if not values:
        raise InputError("holds no samples (did the controllers send feedback?)", source=source,
                         fix=FIX)
    return np.array(values, dtype=np.float64)


def load_feedback_log(path: str | Path) -> FeedbackLogData:
    """Read a feedback log.  Raises :class:`InputError` for a file that is not one."""
    source = str(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        why = err.strerror if isinstance(err, OSError) else "not UTF-8 text"
        raise InputError(f"cannot be read: {why}", source=source, fix=FIX) from err
    lines = text.split("\n")
    lines.pop()  # after the last newline: empty, or a line cut by a kill
    index = next((i for i, line in enumerate(lines) if not line.startswith("#")), None)
    if index is None:
        raise InputError("has no header line", source=source, fix=FIX)
    n = _wheel_count(lines[index].split(","), source, index + 1)
    table = _rows(lines[index + 1:], index + 2, 1 + 2 * n + 6, source)
    return FeedbackLogData(source, t_s=table[:, 0], cmd_radps=table[:, 1:1 + n],
                           meas_radps=table[:, 1 + n:1 + 2 * n],
                           odometry=table[:, 1 + 2 * n:4 + 2 * n], plan=table[:, 4 + 2 * n:])
