"""``--feedback-log FILE.csv``: every feedback sample, written as the stream goes.

One line per sample: its time after row 0 was sent, the command in force, every
wheel's measured speed (interpolated between that wheel's own samples: see
``odometry``), the odometry pose and the planned pose at that time:

    # units: t s after row 0 was sent (host clock), cmd_w0..cmd_w2 rad/s at the wheel ...
    t,cmd_w0,cmd_w1,cmd_w2,meas_w0,meas_w1,meas_w2,x,y,theta,plan_x,plan_y,plan_theta

The plan's pose is in the file, so the file alone draws the figure (``omnistream plot
--feedback FILE.csv``) and says how far the odometry was from the plan, whatever
happens to the table.  Floats are written with ``repr`` (they read back exactly).

A writer thread of its own (never the real-time loop, never the reader of the link)
takes the new samples from the store about every ``FLUSH_EVERY_S`` and writes them as
whole lines with ``os.write`` (no buffer in the process): a process killed with
SIGKILL leaves every round written before it, and a reader drops a last line cut in
the middle.  Like ``--log`` the file is written in place (a record must survive the
process), created before the first frame: a path that cannot be a log (a directory, a
device, a FIFO, one of the inputs, an unwritable place) is bad input, exit 2, before
anything is sent.
"""

from __future__ import annotations

import contextlib
import os
import threading
from pathlib import Path
from typing import Callable, Sequence

import numpy as np

from ..errors import InputError
from ..fileio import check_output
from ..kinematics import Kinematics
from .odometry import Odometry
from .plan import CommandedPlan
from .samples import FeedbackSamples

FLUSH_EVERY_S = 0.05
FIX = "give --feedback-log a new file name in a writable directory, e.g. feedback.csv"
POSE_COLUMNS = ("x", "y", "theta", "plan_x", "plan_y", "plan_theta")


def header(n_wheels: int) -> list[str]:
    """The column names for ``n_wheels``."""
    return (["t"] + [f"cmd_w{i}" for i in range(n_wheels)]
            + [f"meas_w{i}" for i in range(n_wheels)] + list(POSE_COLUMNS))


def units_line(n_wheels: int) -> str:
    """The ``# units:`` comment that opens the file (without newline)."""
    last = n_wheels - 1
    return (f"# units: t s after row 0 was sent (host clock), cmd_w0..cmd_w{last} rad/s at the "
            f"wheel (the command in force), meas_w0..meas_w{last} rad/s at the wheel (measured, "
            "each wheel interpolated between its own samples), x m, y m, theta rad (odometry), "
            "plan_x m, plan_y m, plan_theta rad (the plan at t)")


def check_feedback_log_path(path: str | Path, inputs: Sequence[str | Path] = ()) -> Path:
    """Raises :class:`InputError` (exit 2) for a path the log cannot be written to: a
    directory, a device, a FIFO, a socket, one of ``inputs``, or an unwritable place."""
    try:
        target = check_output(path, inputs, option="{feedback_log}")
    except InputError as err:
        source = None if err.source == "{feedback_log}" else err.source
        raise InputError(err.message, source=source, field="{feedback_log}", fix=FIX) from err
    if target.exists() and not os.access(target, os.W_OK):
        raise InputError("cannot be written: permission denied", source=str(path),
                         field="{feedback_log}", fix=FIX)
    if not os.access(target.parent, os.W_OK | os.X_OK):
        raise InputError("cannot be written: directory not writable", source=str(path),
                         field="{feedback_log}", fix=FIX)
    return target


class FeedbackLog:
    """Writes the samples of ``samples`` to ``path`` from a thread, while the stream goes.

    ``open()`` before the first frame (raises :class:`InputError` if the file cannot be
    created), ``start()`` before the stream, ``close()`` after it.  ``origin_ns()`` gives
    the send time of row 0 on the clock of the samples, or None until it is known (the
    writer waits for it).  ``until_s()`` (optional) is how far (s after row 0) the command
    is known while streaming: a sample after it waits (a stop may come before its row, and
    then the command in force there is the ramp's), until ``close()`` writes the rest
    with the plan of what was sent (``set_plan``).  ``error`` holds a write failure met
    while streaming (the stream goes on).
    """

    def __init__(self, path: str | Path, samples: FeedbackSamples, plan: CommandedPlan,
                 kinematics: Kinematics, origin_ns: Callable[[], int | None],
                 until_s: Callable[[], float | None] | None = None) -> None:
        self.path = Path(path)
        self.samples, self.plan, self.origin_ns = samples, plan, origin_ns
        self.until_s = until_s
        self.odometry = Odometry(kinematics, plan.start_pose)
        self.error: str | None = None
        self.lines_written = 0
        self._fd: int | None = None
        self._cursor = 0
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()  # the thread and close() never write at once

    def open(self) -> "FeedbackLog":
        n = self.samples.n_wheels
        try:
            self._fd = os.open(self.path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)
        except OSError as err:
            raise InputError(f"cannot be written: {err.strerror}", source=str(self.path),
                             field="{feedback_log}", fix=FIX) from err
        self._write_text(units_line(n) + "\n" + ",".join(header(n)) + "\n")
        return self

    def start(self) -> "FeedbackLog":
        self._thread = threading.Thread(target=self._run, name="feedback-log", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.wait(FLUSH_EVERY_S):
            if not self.write_new():
                return

    def _write_text(self, text: str) -> None:
        assert self._fd is not None
        data = memoryview(text.encode())
        while data:
            data = data[os.write(self._fd, data):]

    def lines_for(self, t_s: np.ndarray, radps: np.ndarray, final: bool = False) -> str:
        """The lines of the samples ready among these (times after row 0), advancing the
        odometry (a row waits until every wheel has a sample after it; ``final``: none waits)."""
        t, wheels, poses = self.odometry.advance(t_s, radps, final)
        table = np.column_stack([t, self.plan.held_wheel_radps(t), wheels, poses,
                                 self.plan.pose_at(t)])
        return "".join(",".join(map(repr, row)) + "\n" for row in table.tolist())

    def write_new(self, final: bool = False) -> bool:
        """Write the samples stored since the last call; False after a write error."""
        with self._lock:
            if self._fd is None or self.error is not None:
                return False
            origin = self.origin_ns()
            count = self._ready(origin, final)
            if origin is None or (count == self._cursor and not final):
                return True
            t_ns, radps = self.samples.rows(self._cursor, count)
            try:
                text = self.lines_for((t_ns - origin) * 1e-9, radps, final)
                self._write_text(text)
            except OSError as err:
                self.error = f"{self.path}: feedback log incomplete: {err.strerror or err}"
                return False
            self._cursor = count
            self.lines_written += text.count("\n")
            return True

    def _ready(self, origin: int | None, final: bool) -> int:
        """The samples that may be written now: all of them, or those up to ``until_s``."""
        count = self.samples.count
        until = None if final or self.until_s is None else self.until_s()
        if until is None or origin is None:
            return count
        t_ns, _ = self.samples.rows(self._cursor, count)
        limit = np.array([origin + until * 1e9])
        return self._cursor + int(np.searchsorted(t_ns, limit, side="right")[0])

    def set_plan(self, plan: CommandedPlan) -> None:
        """The plan of what was sent, for the lines still to write (before ``close``)."""
        with self._lock:
            self.plan = plan

    def close(self) -> None:
        """Write what is left and close the file (idempotent; never raises)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        self.write_new(final=True)
        with self._lock:
            if self._fd is not None:
                with contextlib.suppress(OSError):
                    os.close(self._fd)
                self._fd = None

    def discard(self) -> None:
        """Close and remove the file (bad input found after it was opened)."""
        self.close()
        with contextlib.suppress(OSError):
            self.path.unlink()
