"""A simulated robot base on the receiving side of a python-can bus (``virtual`` by default).

It is firmware, not a mirror of the sender: frames go through
``firmware_protocol.Receiver``, the twin of the C reference receiver (CRC-8, seq,
states, ramps at the accel step, EMERGENCY latch, handshake).  Its control tick is
phase-locked to the host: it ticks right after each tick the host sends, and once
per period of silence (by the frames' own arrival stamps), so the watchdog counts
firmware ticks.  Once the handshake selected buffered or segments mode (it is built
with rings of 16 pieces a wheel, as an MCU would be) it ticks on its own ideal clock instead (every period, frames or not, computed from the frames' arrival
stamps): a queued row is playable at firmware time t_k only if it arrived before
t_k, so a host stall shows up exactly as far as the lead did not cover it.  It answers a CONFIG with its STATUS echo (and sends STATUS from
then on).  The motor outputs (controller units) are turned back into rad/s at the
wheel (scale, gear ratio, directions) and through the forward kinematics into a
body twist.  The receive thread only feeds the receiver and keeps the applied
outputs; the pose is integrated after the stream (vectorised), so the simulation
costs the real-time loop as little as it can.  There is no motor: each applied output
also goes through the motor model of ``firmware_protocol.motor`` (a first-order lag, a
per-wheel scale, noise), whose speeds the base sends as FEEDBACK (B+4, B+5) at the
model's rate while the stream runs; the pose lines below stay the firmware's applied
outputs (what the protocol delivered), the FEEDBACK is what the wheels did.

Integration: each applied tick is a sample of the wheel speeds at time
``seq * period`` (seq gaps = skipped rows stretch the interval).  The pose is
integrated with the trapezoid rule on the heading and on the world-frame
velocity: O(dt^2).  A rectangle (zero-order hold) rule is O(dt): about
``v * dt / 2`` off mid-path (0.2 to 1 mm on the paper's case study at 1 kHz),
and only lucky at the end because the base starts and ends at rest.
"""

from __future__ import annotations

import math
import random
import threading
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

import firmware_protocol as fp
from firmware_protocol.motor import MotorBank, MotorModel
from firmware_protocol.definition import SEGMENT_RING_PIECES

from .defaults import DRY_RUN_LEAD_MS
from .kinematics import Kinematics, wheel_radps_from_controller, world_from_body
from .tableview import StreamTable

RECV_POLL_S = 0.005
CLOCK_POLL_S = 0.002  # buffered mode: the firmware's own clock ticks at least this often
CLOCK_MARGIN_S = 0.002  # ticks on its own clock only this far behind now (frames in flight first)
DRAIN_IDLE_S = 0.05
SETTLE_TICKS = 100_000  # ticks after the stream at most (watchdog + a full-scale ramp at 1 LSB/tick)
# The simulated base is not an MCU: its ring, and the dry run's default lead, cover a stall of the
# host (this process, the firmware's thread included) of a second, where a real stream keeps the
# firmware's limits (fp.BUFFER_ROWS, --lead-ms 100): a dry run on a loaded machine reports what
# the host did, it does not fail on it (DRY_RUN_LEAD_MS, in streamer.defaults).
MAX_RING_ROWS = 32768  # the protocol's seq arithmetic: a ring of at most half the 16-bit seq space
RING_MODES = (fp.Mode.BUFFERED, fp.Mode.SEGMENTS)  # the firmware's clock plays a ring


def dry_run_ring_rows(rate_hz: float, lead_ms: float) -> int:
    """The simulated firmware's ring: a power of two holding the lead (at least a second of rows)
    with a quarter to spare, at most ``MAX_RING_ROWS``."""
    rows = math.ceil(max(lead_ms, DRY_RUN_LEAD_MS) * rate_hz / 1000.0)
    want = rows + rows // 4 + 16
    return min(MAX_RING_ROWS, max(fp.BUFFER_ROWS, 1 << (want - 1).bit_length()))


def firmware_config(table: StreamTable, base_id: int) -> fp.ReceiverConfig:
    """The simulated firmware's configuration: the table's wheels, rate and scale, an accel step
    (LSB per tick) of the robot's limit plus 2 LSB of rounding, or the table's largest row-to-row
    change if that is larger, so a valid table is never distorted by the firmware's ramp, and a
    boot id drawn now (each simulated base is a new boot)."""
    robot = table.robot
    limit = robot.max_wheel_accel_radps2 * robot.gear_ratio / (table.rate_hz * table.scale_radps_per_lsb)
    payload = np.asarray(table.payload_lsb(), dtype=np.int64)
    largest = int(np.abs(np.diff(payload, axis=0)).max()) if len(payload) > 1 else 0
    step = min(0xFFFF, max(math.ceil(limit) + 2, largest))
    return fp.ReceiverConfig(table.n_wheels, base_id, step, round(table.rate_hz * 1000),
                             table.scale_radps_per_lsb, boot_id=random.randrange(0x10000),
                             modes=fp.Mode.LIVE | fp.Mode.BUFFERED | fp.Mode.SEGMENTS)


@dataclass(frozen=True)
class SimReport:
    """What the simulated base saw, and where it ended up (SI; errors in mm and deg)."""

    frames_received: int
    ticks_applied: int
    crc_errors: int
    seq_gaps: int
    rejected_frames: int
    watchdog_trips: int
    stop_count: int
    stop_reason: int | None
    final_pose: tuple[float, float, float]      # x m, y m, theta rad
    planned_pose: tuple[float, float, float]
    pose_error_mm: float
    heading_error_deg: float
    realtime_pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    realtime_pose_error_mm: float = 0.0
    realtime_heading_error_deg: float = 0.0
    buffered: bool = False
    segments: bool = False
    row_error_lsb: int = 0  # the largest |row played - table row| (segments: evaluated vs the rows)
    holes: int = 0
    underruns: int = 0
    accel_step_lsb: int = 0
    applied_seq: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), repr=False)
    tick_output_lsb: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.int64),
                                        repr=False)
    tick_s: np.ndarray = field(default_factory=lambda: np.zeros(0), repr=False)
    tick_state: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64), repr=False)
    stop_arrival_s: float | None = None
    stop_row: int = -1  # the table row the poses are compared at (where the stream stopped)

    @property
    def rows_in_order(self) -> bool:
        """Whether the firmware took the rows 0, 1, 2, ... each once (mod 65536), nothing else."""
        seq = self.applied_seq
        return bool(seq.size and np.array_equal(seq, np.arange(seq.size) % 65536))

    @property
    def largest_step_lsb(self) -> int:
        """The largest change of any output between two firmware ticks (starting from zero)."""
        out = self.tick_output_lsb
        if out.size == 0:
            return 0
        full = np.vstack([np.zeros((1, out.shape[1]), dtype=out.dtype), out])
        return int(np.abs(np.diff(full, axis=0)).max())

    def lines(self) -> list[str]:
        """The simulated base's report, one fact per line."""
        reason = "none" if self.stop_reason is None else _reason_name(self.stop_reason)
        x, y, th = self.final_pose
        px, py, pth = self.planned_pose
        return [
            f"sim frames     {self.frames_received} received, {self.ticks_applied} ticks applied",
            f"sim errors     CRC {self.crc_errors}, seq gaps {self.seq_gaps}, "
            f"rejected {self.rejected_frames}, watchdog trips {self.watchdog_trips}",
            f"sim stop       {self.stop_count} STOP frames, reason {reason}",
            f"pose at stop   x {x:.4f} m, y {y:.4f} m, theta {math.degrees(th):.3f} deg "
            f"(plan x {px:.4f} m, y {py:.4f} m, theta {math.degrees(pth):.3f} deg)",
            f"pose error     {self.pose_error_mm:.3f} mm, {self.heading_error_deg:.4f} deg at row "
            f"{self.stop_row + 1} (applied setpoints at their seq times, against the plan at the "
            "row where the stream stopped)",
            f"real time      {self.realtime_pose_error_mm:.3f} mm, "
            f"{self.realtime_heading_error_deg:.4f} deg (each setpoint held as the firmware applied "
            f"it, tick by tick: ramps at its accel step, the {fp.WATCHDOG_MS} ms watchdog)",
        ] + self._ring_lines()

    def _ring_lines(self) -> list[str]:
        order = 'each once, in order' if self.rows_in_order else 'NOT each once in order'
        if self.segments:
            within = ("within" if self.row_error_lsb <= 1 else "NOT within")
            return [f"sim segments   evaluated on its own clock: {self.ticks_applied} ticks, {order}; "
                    f"every tick {within} 1 LSB of the row table (largest difference "
                    f"{self.row_error_lsb} LSB); holes {self.holes}, underruns {self.underruns}"]
        if self.buffered:
            return [f"sim buffer     played on its own clock: {self.ticks_applied} rows, {order}; "
                    f"holes {self.holes}, underruns {self.underruns}"]
        return []


def _reason_name(code: int) -> str:
    try:
        return fp.StopReason(code).name.lower().replace("_", " ")
    except ValueError:
        return f"unknown code {code}"


class SimulatedBase:
    """Receives native-protocol CAN frames on a python-can channel in a thread."""

    def __init__(self, table: StreamTable, channel: str, *, base_id: int = fp.DEFAULT_BASE_ID,
                 interface: str = "virtual", paced: bool = True,
                 config: fp.ReceiverConfig | None = None,
                 buffer_rows: int = fp.BUFFER_ROWS, motor: MotorModel | None = None) -> None:
        """``table`` is the SetpointTable being streamed (robot, scale, plan to compare).

        ``interface`` is the python-can interface of ``channel``: ``virtual`` (in
        this process), or e.g. ``socketcan`` on vcan0, where the kernel's local
        loopback delivers this process's own frames and candump can watch them.
        ``paced=False`` is for a host that is not paced in real time (a fake clock in
        tests): the firmware then ticks once per host tick only, gaps in the arrival
        stamps are not silence, and the watchdog runs only after the stream.
        ``buffer_rows`` is the ring of its buffered mode (a dry run's: :func:`dry_run_ring_rows`).
        ``motor``: what its FEEDBACK reports (None: no FEEDBACK).
        Raises what ``can.Bus`` raises for a channel it cannot open.
        """
        import can
        self.table = table
        self._rx = fp.Receiver(config or firmware_config(table, base_id), buffer_rows,
                               segment_pieces=SEGMENT_RING_PIECES)
        self._states: list[int] = []             # per firmware tick: the receiver's state
        self._stop_s: float | None = None        # arrival of the first STOP frame
        self._base_id = base_id
        self._last_tick_s: float | None = None
        self._talk = False  # STATUS is sent once the host has sent a CONTROL frame (a handshake)
        self._paced = paced
        self._bus: Any = can.Bus(interface=interface, channel=channel)
        self._ramping: list[bool] = []             # per row taken: a STOP-ramp tick (after the table)
        self._seq: list[int] = []                  # per row the firmware took: its seq,
        self._out: list[tuple[int, ...]] = []      # and its setpoints (zero without ENABLE)
        self._tick_s: list[float] = []             # per firmware tick: its time,
        self._applied: list[tuple[int, ...]] = []  # the output the firmware applied,
        self._tick_ramping: list[bool] = []        # and whether the host's stop ramp had begun
        self._frames = 0
        self._motors = None if motor is None or not motor.feedback_hz else MotorBank(
            motor, table.n_wheels, table.rate_hz, table.scale_radps_per_lsb)
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._run, name="simulated-base", daemon=True)

    def start(self) -> "SimulatedBase":
        self._thread.start()
        return self

    def __enter__(self) -> "SimulatedBase":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Stop the thread if it runs and release the bus (idempotent; for error paths)."""
        self._stopping.set()
        if self._thread.is_alive():
            self._thread.join()
        if self._bus is not None:
            self._bus.shutdown()
            self._bus = None

    def _tick(self, now_s: float) -> None:
        """One firmware tick at ``now_s``: keeps the row it took and its output, sends STATUS due."""
        rx, taken = self._rx, self._rx.rows_taken
        rx.tick()
        self._last_tick_s = now_s
        if rx.rows_taken != taken:
            row = rx.last_row
            assert row is not None  # a row was taken
            self._seq.append(row.seq)
            self._ramping.append(bool(row.flags & fp.Flag.STOP))
            self._out.append(row.wheel_lsb if row.flags & fp.Flag.ENABLE else (0,) * len(row.wheel_lsb))
        self._tick_s.append(now_s)
        snap = rx.snapshot()
        n = self.table.n_wheels  # a firmware configured for other wheels (a mismatch test): cut/pad
        self._applied.append(snap.wheel_lsb if len(snap.wheel_lsb) == n
                             else (tuple(snap.wheel_lsb) + (0,) * n)[:n])
        self._states.append(int(snap.state))
        self._tick_ramping.append(bool(self._ramping) and self._ramping[-1])
        if self._motors is not None:
            self._feedback(self._motors.step(self._applied[-1]))
        while (frame := rx.poll_can_tx()) is not None:
            if self._talk and self._bus is not None:
                import can
                self._bus.send(can.Message(arbitration_id=frame[0], data=frame[1], is_extended_id=False))

    def _feedback(self, measured: tuple[int, ...] | None) -> None:
        """Send the motors' measured speeds (while the stream runs: not in the settle ticks)."""
        if measured is not None and self._bus is not None and not self._stopping.is_set():
            import can
            for ident, data in fp.encode_can_feedback(measured, self._base_id):
                self._bus.send(can.Message(arbitration_id=ident, data=data, is_extended_id=False))

    def _idle_ticks(self, now_s: float) -> None:
        period = self.table.period_s
        while self._last_tick_s is not None and now_s - self._last_tick_s >= period:
            self._tick(self._last_tick_s + period)

    def _run(self) -> None:
        rx, recv = self._rx, self._bus.recv
        idle_since = None
        while True:
            clocked = self._paced and rx.mode in RING_MODES and self._last_tick_s is not None
            msg = recv(CLOCK_POLL_S if clocked else RECV_POLL_S)
            if msg is None:
                if clocked:  # buffered: the firmware's clock plays the ring, frames or not
                    self._idle_ticks(time.time() - CLOCK_MARGIN_S)
                idle_since = idle_since or time.monotonic()
                if self._stopping.is_set() and time.monotonic() - idle_since >= DRAIN_IDLE_S:
                    return
                continue
            idle_since = None
            self._frames += 1
            if self._paced:
                self._idle_ticks(msg.timestamp)
            self._talk = self._talk or msg.arbitration_id == self._base_id + 7
            if msg.arbitration_id == self._base_id + 3 and self._stop_s is None:
                self._stop_s = msg.timestamp
            rx.feed_can(msg.arbitration_id, bool(msg.is_extended_id), bool(msg.is_remote_frame), msg.dlc,
                        bytes(msg.data))
            if rx.pending() and not (clocked and self._paced):
                self._tick(msg.timestamp)  # live: the firmware ticks right after the host's tick

    def finish(self, stop_row: int | None = None) -> SimReport:
        """Drain the bus, stop the thread, let the firmware tick on (a STOP ramps out, silence
        trips the watchdog), integrate the pose and report.

        ``stop_row`` is the last table row the host sent (default: the last row; in buffered
        mode the last row the firmware played, as the host cannot know it): the pose is
        compared with the plan there, over the table rows applied (the ramp after an
        interrupted stream moves the base on, off the plan).
        """
        self._stopping.set()
        if self._thread.is_alive():
            self._thread.join()
        self._talk = False  # nobody listens any more
        # the firmware goes on ticking: a STOP ramps out, silence without one trips the watchdog
        start = self._last_tick_s or 0.0
        for k in range(1, SETTLE_TICKS + 1):
            if self._rx.state in (fp.ReceiverState.DISARMED, fp.ReceiverState.LATCHED):
                break
            self._tick(start + k * self.table.period_s)
        self.close()
        if stop_row is None:
            played = [q for q, ramp in zip(self._seq, self._ramping) if not ramp]
            buffered = self._rx.mode in RING_MODES
            stop_row = played[-1] if buffered and played else self.table.rows - 1
        return self._report(max(0, min(stop_row, self.table.rows - 1)))

    def _report(self, stop_row: int) -> SimReport:
        t = self.table
        table_rows = ~np.asarray(self._ramping, dtype=bool)
        pose = integrate_applied(t, np.asarray(self._seq, dtype=np.int64)[table_rows],
                                 np.asarray(self._out, dtype=np.float64).reshape(-1, t.n_wheels)[table_rows])
        firmware_ticks = ~np.asarray(self._tick_ramping, dtype=bool)  # not the host's stop ramp
        held = np.asarray(self._applied, dtype=np.float64).reshape(-1, t.n_wheels)
        realtime = integrate_held(t, np.asarray(self._tick_s, dtype=np.float64)[firmware_ticks],
                                  held[firmware_ticks])
        planned = (float(t.x_m[stop_row]), float(t.y_m[stop_row]), float(t.theta_rad[stop_row]))
        c = self._rx.snapshot()
        reason = self._rx.stop_reason
        rejected = sum(c.counter(k) for k in ("crc", "missing", "bad_frame", "rejected_rows", "overflow"))
        applied = np.asarray(self._applied, dtype=np.int64).reshape(-1, t.n_wheels)
        return SimReport(
            frames_received=self._frames, ticks_applied=len(self._seq), crc_errors=c.counter("crc"),
            seq_gaps=seq_jumps(np.asarray(self._seq, dtype=np.int64)), rejected_frames=rejected,
            watchdog_trips=c.counter("watchdog_trips"), stop_count=c.counter("stops"),
            stop_reason=None if reason is None else int(reason), final_pose=pose,
            planned_pose=planned, stop_row=stop_row,
            pose_error_mm=1000.0 * math.hypot(pose[0] - planned[0], pose[1] - planned[1]),
            heading_error_deg=abs(math.degrees(_wrap(pose[2] - planned[2]))),
            realtime_pose=realtime,
            realtime_pose_error_mm=1000.0 * math.hypot(realtime[0] - planned[0],
                                                       realtime[1] - planned[1]),
            realtime_heading_error_deg=abs(math.degrees(_wrap(realtime[2] - planned[2]))),
            buffered=self._rx.mode in RING_MODES, segments=self._rx.mode == fp.Mode.SEGMENTS,
            row_error_lsb=row_error(t, np.asarray(self._seq, dtype=np.int64)[table_rows],
                                    np.asarray(self._out, dtype=np.int64).reshape(-1, t.n_wheels)[table_rows]),
            holes=c.counter("holes"),
            underruns=c.counter("underruns"), accel_step_lsb=self._rx.cfg.accel_step_lsb,
            applied_seq=np.asarray(self._seq, dtype=np.int64), tick_output_lsb=applied,
            tick_s=np.asarray(self._tick_s, dtype=np.float64),
            tick_state=np.asarray(self._states, dtype=np.int64), stop_arrival_s=self._stop_s)


def row_error(table: StreamTable, seq: np.ndarray, rows_lsb: np.ndarray) -> int:
    """The largest difference (LSB) between a row the firmware took (its setpoints) and the table
    row of its seq (unwrapped from the first, which is row 0 or later); 0 when none was taken."""
    if seq.size == 0:
        return 0
    index = int(seq[0]) + np.concatenate([[0], np.cumsum(np.diff(seq) % 65536)])
    keep = index < table.rows
    payload = np.asarray(table.payload_lsb(), dtype=np.int64)
    return int(np.abs(rows_lsb[keep] - payload[index[keep]]).max(initial=0))


def seq_jumps(seq: np.ndarray) -> int:
    """Steps other than +1 (mod 65536) between consecutive rows: the rows the host skipped, as on
    the wire (the firmware's own ``seq_gaps`` counts them only while it is ARMED)."""
    return int(np.count_nonzero(np.diff(seq) % 65536 != 1)) if seq.size > 1 else 0


def _wrap(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def integrate_applied(table: StreamTable, seq: np.ndarray, output_lsb: np.ndarray) -> tuple[float, float, float]:
    """Pose (x m, y m, theta rad) after the applied ticks, from the table's initial pose.

    ``seq`` (k,) are the applied seqs (mod 65536, unwrapped here), ``output_lsb``
    (k, n) the motor outputs in controller units.  Trapezoid rule; see the module doc.
    """
    start = (float(table.x_m[0]), float(table.y_m[0]), float(table.theta_rad[0]))
    if seq.size < 2:
        return start
    wheel_radps = wheel_radps_from_controller(output_lsb * table.scale_radps_per_lsb, table.robot)
    vxb, vyb, omega = Kinematics.from_robot(table.robot).forward(wheel_radps)
    dt_s = (np.diff(seq) % 65536) * table.period_s
    theta = start[2] + np.concatenate([[0.0], np.cumsum(0.5 * dt_s * (omega[:-1] + omega[1:]))])
    vx, vy = world_from_body(theta, vxb, vyb)
    x = start[0] + float(np.sum(0.5 * dt_s * (vx[:-1] + vx[1:])))
    y = start[1] + float(np.sum(0.5 * dt_s * (vy[:-1] + vy[1:])))
    return x, y, float(theta[-1])


def integrate_held(table: StreamTable, arrival_s: np.ndarray, output_lsb: np.ndarray) -> tuple[float, float, float]:
    """Pose (x m, y m, theta rad) of a base that holds each applied output in real time.

    ``arrival_s`` (k,) are the times the outputs took effect (the simulated base passes
    its firmware ticks), ``output_lsb`` (k, n) the outputs.  Output i drives the motors from
    ``arrival_s[i]`` until ``arrival_s[i + 1]`` or for ``WATCHDOG_MS`` at most
    (then the watchdog zeroes them); the last one is followed by the STOP or the
    watchdog.  Zero-order hold, integrated exactly for a constant twist per step
    up to the heading's midpoint rule.
    """
    start = (float(table.x_m[0]), float(table.y_m[0]), float(table.theta_rad[0]))
    if arrival_s.size == 0:
        return start
    watchdog_s = fp.WATCHDOG_MS * 1e-3
    held_s = np.minimum(np.diff(arrival_s, append=np.inf), watchdog_s)
    wheel_radps = wheel_radps_from_controller(output_lsb * table.scale_radps_per_lsb, table.robot)
    vxb, vyb, omega = Kinematics.from_robot(table.robot).forward(wheel_radps)
    theta = start[2] + np.concatenate([[0.0], np.cumsum(omega * held_s)])
    vx, vy = world_from_body(0.5 * (theta[:-1] + theta[1:]), vxb, vyb)
    return (start[0] + float(np.sum(vx * held_s)), start[1] + float(np.sum(vy * held_s)),
            float(theta[-1]))
