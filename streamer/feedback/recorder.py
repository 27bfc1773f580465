"""The feedback of one stream: read as it arrives, logged as it goes, reported at the end.

The session enters one :class:`FeedbackRecorder` in its ExitStack (:func:`open_recorder`).
What it reads comes from the protocol's registry entry (``feedback``: a
:class:`~streamer.feedback.readers.FeedbackSource`); where it reads it depends on who owns
the link's receive side:

* a session that shakes hands (native) has a STATUS reader on the link: the recorder is
  its ``on_message`` (every non-STATUS frame or message with its arrival time, on the
  reader's thread), so no second reader ever opens a serial port;
* otherwise (ODrive, VESC, CANopen; native without a handshake) nothing else reads the
  link, and a thread of the recorder's own takes the transport's ``receive``.

Either way each sample is stamped with ``time.perf_counter_ns()`` on arrival (the clock
the loop stamps its sends with) and stored in a preallocated store; the real-time loop
does none of it.  The ``--feedback-log`` writer follows the store from its own thread.
The time origin is the player's (``row0_ns()``: the send of row 0, or of PLAY in
buffered mode); the plan compared against is what was sent (:func:`plan.sent_plan`).
"""

from __future__ import annotations

import contextlib
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

import firmware_protocol as fp
from firmware_protocol.motor import MotorModel

from ..errors import FirmwareRestart, FirmwareSilent, InputError, TransportError
from ..kinematics import Kinematics
from ..tableview import StreamTable
from .log import FeedbackLog, check_feedback_log_path
from .plan import CommandedPlan, sent_plan
from .readers import FeedbackSource
from .report import LABEL, FeedbackReport, analyse
from .samples import FeedbackSamples, capacity_for

POLL_S = 0.005          # the recorder's own thread: receive timeout (how soon it sees stop)
TAIL_S = 0.15           # after the play: feedback still read this long (the motors settle)
START_MARGIN_S = 2.0    # samples before row 0 (handshake, start ticks) the store has room for


@dataclass(frozen=True)
class FeedbackOptions:
    """``read``: None reads where the controllers send it (the default), True always
    (``--feedback``), False never (``--no-feedback``).  ``log_path``: ``--feedback-log``.
    ``motor``: the simulated base's motor model in a dry run (None: an ideal motor at the
    stream's ``feedback_rate_hz``); ``motor_options`` the motor options given (only a dry
    run has a motor model)."""

    read: bool | None = None
    log_path: str | None = None
    motor: MotorModel | None = None
    motor_options: tuple[str, ...] = ()

    def check(self, dry_run: bool, table: StreamTable, inputs: list[str]) -> None:
        """Raises :class:`InputError` (exit 2) before the link opens."""
        if self.motor_options and not dry_run:
            option = self.motor_options[0]
            raise InputError("the motor model is the simulated base's", source=option,
                             fix=f"add {{dry_run}}, or give {option} to the emulator "
                                 "(python -m firmware_protocol emulate)")
        problem = None if self.motor is None else self.motor.problem(table.n_wheels)
        if problem is not None:
            raise InputError(problem[1], source=problem[0], fix=problem[2])
        if self.motor is not None and self.motor.feedback_hz > table.rate_hz:
            raise InputError(f"above the stream rate {table.rate_hz:g} Hz (the simulated base "
                             "sends FEEDBACK on its ticks)", source="--feedback-hz",
                             fix=f"use at most --feedback-hz {table.rate_hz:g}")
        if self.log_path and self.read is False:
            raise InputError("records the feedback, which --no-feedback turns off",
                             option="feedback_log", fix="drop --no-feedback or {feedback_log}")
        if self.log_path:
            check_feedback_log_path(self.log_path, inputs)

    def reads(self, source: FeedbackSource | None) -> bool:
        """Whether a stream reads ``source`` back."""
        if source is None or self.read is False:
            return False
        return self.read is True or bool(self.log_path) or source.expected is not False

    def sim_motor(self, feedback_rate_hz: float) -> MotorModel:
        """The dry run's motor model (an ideal one at ``feedback_rate_hz`` unless given)."""
        return self.motor if self.motor is not None else MotorModel(feedback_hz=feedback_rate_hz)


@dataclass(frozen=True)
class FeedbackResult:
    """The report of a stream's feedback, the controllers' faults and the log."""

    report: FeedbackReport
    faults: tuple[str, ...] = ()
    log_path: str | None = None
    log_lines: int = 0
    log_error: str | None = None
    motor: MotorModel | None = None  # the simulated base's, in a dry run

    def lines(self) -> list[str]:
        lines = self.report.lines()
        if self.motor is not None:
            lines.insert(1, LABEL.format("motor model") + "simulated base: " + self.motor.describe())
        lines += [LABEL.format("controller") + fault for fault in self.faults]
        if self.log_path is not None:
            lines.append(LABEL.format("feedback log") + f"{self.log_path}: {self.log_lines} lines")
        return lines


def row0_ns(player: Any) -> int | None:
    """When row 0 went out on the loop's clock (the player's ``row0_ns``), or None."""
    hook = getattr(player, "row0_ns", None)
    return hook() if callable(hook) else None


def commanded_until_s(player: Any, period_s: float) -> float | None:
    """How far (s after row 0) the command is known while the player runs: through the row it
    sent (live) or plays (buffered) last; None before any."""
    live = getattr(player, "live", None)
    record = None if live is None else live.table
    if record is None or record.count == 0:
        return None
    return (int(record.index[record.count - 1]) + 1) * period_s


def last_row_of(play: Any) -> int:
    """The last table row a finished play commanded (buffered: the row reached at the STOP)."""
    if play.stop_row is not None:
        return int(play.stop_row)
    buffered = play.buffered
    if buffered is not None:
        return int(buffered.rows_sent - buffered.queued_at_stop) - 1
    return int(play.result.table.last_index)


class FeedbackRecorder:
    """Reads ``source`` on a link during one stream (see the module docstring).

    ``player()`` gives the session's player once negotiated (None before).  Enter it before
    the first frame (the log file is created then: :class:`InputError` if it cannot be),
    :meth:`listen` once the link is open, :meth:`start` before the stream, :meth:`finish`
    after it; leaving the context stops whatever still runs (idempotent)."""

    def __init__(self, source: FeedbackSource, table: StreamTable, options: FeedbackOptions,
                 player: Callable[[], Any], motor: MotorModel | None = None) -> None:
        self.source, self.table, self.options, self._player = source, table, options, player
        self.kinematics = Kinematics.from_robot(table.robot)
        duration_s = table.rows * float(table.period_s) + START_MARGIN_S + TAIL_S
        self.samples = FeedbackSamples(table.n_wheels,
                                       capacity_for(duration_s, source.samples_per_s))
        self.motor = motor
        self.faults: dict[int, str] = {}
        self.errors = 0           # items the readers could not take (never raised on a reader thread)
        self.error: TransportError | None = None  # the own thread's link failure
        self._decoder: Any = None  # serial bytes -> native messages (own thread only)
        self._status_reader: Any = None
        self._transport: Any = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._log = (FeedbackLog(options.log_path, self.samples, CommandedPlan.from_table(table),
                                 self.kinematics, self._origin_ns, self._until_s)
                     if options.log_path else None)

    # ------------------------------------------------------------------ time

    def _origin_ns(self) -> int | None:
        return row0_ns(self._player())

    def _until_s(self) -> float | None:
        return commanded_until_s(self._player(), float(self.table.period_s))

    # ------------------------------------------------------------------ reading

    def on_item(self, item: Any, t_ns: int) -> None:
        """One frame, message or chunk of serial bytes that arrived at ``t_ns`` (a reader's
        thread; never raises)."""
        try:
            if isinstance(item, (bytes, bytearray, memoryview)):
                if self._decoder is None:
                    self._decoder = fp.SerialStreamDecoder()
                for message in self._decoder.feed(item):
                    self._message(message, t_ns)
            elif hasattr(item, "arbitration_id"):
                self._frame(item, t_ns)
            else:
                self._message(item, t_ns)
        except Exception:  # a reader thread must go on (the STATUS reader's above all)
            self.errors += 1

    def _message(self, message: Any, t_ns: int) -> None:
        speeds = None if self.source.messages is None else self.source.messages(message)
        if speeds is not None:
            self.samples.append(t_ns, speeds[0], speeds[1])

    def _frame(self, msg: Any, t_ns: int) -> None:
        if msg.is_error_frame or msg.is_remote_frame:
            return
        frames, status = self.source.frames, self.source.status
        speeds = None if frames is None else frames(msg.arbitration_id, msg.data,
                                                    msg.is_extended_id)
        if speeds is not None:
            self.samples.append(t_ns, speeds[0], speeds[1])
        elif status is not None and (fault := status(msg)) is not None:
            self.faults.setdefault(fault[0], f"wheel {fault[0]}: {fault[1]}")

    def listen(self, transport: Any, status_reader: Any = None) -> None:
        """Read on the STATUS reader's thread when there is one, else on a thread of its own."""
        if status_reader is not None:
            self._status_reader = status_reader
            status_reader.on_message = self.on_item
            return
        self._transport = transport
        self._thread = threading.Thread(target=self._run, name="feedback-reader", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        receive, clock = self._transport.receive, time.perf_counter_ns
        while not self._stop.is_set():
            try:
                item = receive(POLL_S)
            except TransportError as err:  # the sender sees the link fail on its own
                self.error = err
                return
            if item is not None:
                self.on_item(item, clock())

    # ------------------------------------------------------------------ life cycle

    def __enter__(self) -> "FeedbackRecorder":
        if self._log is not None:
            self._log.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def start(self) -> None:
        """The ``--feedback-log`` writer's thread (before the stream)."""
        if self._log is not None:
            self._log.start()

    def _stop_reading(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(1.0)
            self._thread = None
        if self._status_reader is not None:
            self._status_reader.on_message = None
            self._status_reader = None

    def close(self) -> None:
        """Stop reading and close the log (idempotent)."""
        self._stop_reading()
        if self._log is not None:
            self._log.close()

    def finish(self, play: Any, max_wheel_accel_radps2: float) -> FeedbackResult | None:
        """After the play: the tail read, reading stopped, the log written to its end, the
        report against what was sent (None when there is nothing to say: no row went out, or
        nothing arrived from a source not expected to send).  No tail after a firmware that
        restarted or went silent: nothing more will come, and the stream's exit is not delayed."""
        gone = isinstance(getattr(getattr(play, "result", None), "error", None),
                          (FirmwareRestart, FirmwareSilent))
        if self.samples.count and not gone:
            time.sleep(TAIL_S)
        self._stop_reading()
        plan = sent_plan(self.table, last_row_of(play), max_wheel_accel_radps2)
        log = self._log
        if log is not None:
            log.set_plan(plan)
            log.close()
        origin = self._origin_ns()
        expected = self.options.read is True or self.source.expected is True
        if origin is None or not (self.samples.count or expected or log is not None):
            return None
        report = analyse(self.samples, plan, self.kinematics, origin, self.source.name)
        return FeedbackResult(report, tuple(self.faults[w] for w in sorted(self.faults)),
                              log_path=None if log is None else str(log.path),
                              log_lines=0 if log is None else log.lines_written,
                              log_error=None if log is None else log.error, motor=self.motor)


def open_recorder(stack: contextlib.ExitStack, entry: Any, adapter: Any, transport: Any,
                  status_reader: Any, options: FeedbackOptions, player: Callable[[], Any],
                  motor: MotorModel | None = None) -> FeedbackRecorder | None:
    """The recorder of a session, entered in ``stack`` and listening, or None when this
    protocol's feedback is not read (``options.reads``).  ``motor``: the dry run's model (for
    the report)."""
    source = entry.feedback_source(adapter)
    if not options.reads(source):
        return None
    recorder = stack.enter_context(FeedbackRecorder(source, adapter.table, options, player, motor))
    recorder.listen(transport, status_reader)
    return recorder
