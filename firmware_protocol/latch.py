"""``CanLatch``: the firmware's receive logic in Python, for the simulated base and
the dry run (and the reference the C header's ``omni_can_latch`` is tested against).

Rules (PROTOCOL.md, "Receiver rules"): SETPOINT frames are latched; a SYNC applies
them only if every setpoint frame of the tick arrived since the previous SYNC and
the CRC-8 matches; a STOP zeroes the motors; no valid SYNC for WATCHDOG_MS zeroes
the motors.  Frames outside the id block are other nodes' traffic and are ignored.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

from .crc import crc8
from .definition import (CAN_BY_OFFSET, DEFAULT_BASE_ID, RESERVED_ID_SPAN,
                         WATCHDOG_MS, ErrorFlag, Flag, StatusFlag,
                         StopReason, frames_per_tick)
from ._checks import check_base_id, check_int
from .definition import ReceiverState
from .messages import StatusFaults, StatusState, enum_value

_SETPOINT_OFFSETS = (0, 1)
_SYNC_OFFSET = 2
_STOP_OFFSET = 3


@dataclass
class LatchErrors:
    """Frames the latch rejected, by kind (mutable counters)."""

    crc: int = 0  # SYNC whose CRC-8 does not match the latched payload
    missing_setpoint: int = 0  # SYNC before every setpoint frame of its tick arrived
    bad_length: int = 0  # a frame of the block with the wrong DLC
    unknown_id: int = 0  # an id of the block no message uses (none in v2)
    seq_gap: int = 0  # applied seq not previous + 1 (the tick is still applied)

    @property
    def rejected(self) -> int:
        """Frames dropped (seq gaps are counted but the tick was applied)."""
        return self.crc + self.missing_setpoint + self.bad_length + self.unknown_id

    def as_dict(self) -> dict[str, int]:
        return asdict(self)


@dataclass(frozen=True)
class AppliedSetpoint:
    """A tick the latch applied: raw setpoints and flags (motors at zero unless ENABLE)."""

    seq: int
    flags: Flag
    wheel_lsb: tuple[int, ...]

    @property
    def output_lsb(self) -> tuple[int, ...]:
        """What the motors get: the setpoints if ENABLE is set, else zeros."""
        return self.wheel_lsb if self.flags & Flag.ENABLE else (0,) * len(self.wheel_lsb)


class CanLatch:
    """Firmware-like receiver for ``n_wheels`` wheels on ``base_id``."""

    def __init__(self, n_wheels: int, base_id: int = DEFAULT_BASE_ID) -> None:
        """Raises ``EncodeError`` if n_wheels is not 1..8 or base_id is out of range."""
        self.n_wheels = check_int("n_wheels", n_wheels, 1, 8)
        self.base_id = check_base_id(base_id)
        self._banks = frames_per_tick(n_wheels)
        self._latched = [bytes(8)] * self._banks
        self._received = [False] * self._banks
        self.errors = LatchErrors()
        self.applied_count = 0
        self.last_applied: AppliedSetpoint | None = None
        self.output_lsb: tuple[int, ...] = (0,) * n_wheels
        self.stopped = False
        self.stop_count = 0
        self.stop_reason: StopReason | int | None = None
        self.watchdog_trips = 0
        self.watchdog_expired = False
        self._last_valid_s: float | None = None

    def feed(self, arbitration_id: int, data: bytes | bytearray | memoryview,
             t_s: float | None = None) -> AppliedSetpoint | None:
        """Process one received frame; returns the tick applied by a valid SYNC, else None.

        ``t_s`` (any monotonic clock, s) stamps a valid SYNC for ``check_watchdog``.
        A STOP sets ``stopped``, ``stop_reason`` (StopReason, or the raw int of an
        unknown code: firmware treats it as EMERGENCY) and zeroes ``output_lsb``.
        Never raises on bad frames: they are counted in ``errors``.
        """
        offset = arbitration_id - self.base_id
        if not 0 <= offset < RESERVED_ID_SPAN:
            return None
        data = bytes(data)
        if offset in _SETPOINT_OFFSETS:
            self._latch(offset, data)
        elif offset == _SYNC_OFFSET:
            return self._sync(data, t_s)
        elif offset == _STOP_OFFSET:
            self._stop(data)
        elif offset not in CAN_BY_OFFSET:
            self.errors.unknown_id += 1
        return None  # firmware-to-host frames (FEEDBACK, STATUS) are not for the latch

    def _latch(self, bank: int, data: bytes) -> None:
        if len(data) != 8:
            self.errors.bad_length += 1
        elif bank < self._banks:
            self._latched[bank] = data
            self._received[bank] = True

    def _sync(self, data: bytes, t_s: float | None) -> AppliedSetpoint | None:
        complete = all(self._received)
        self._received = [False] * self._banks
        if len(data) != 4:
            self.errors.bad_length += 1
            return None
        if not complete:
            self.errors.missing_setpoint += 1
            return None
        if crc8(data[:3], crc8(b"".join(self._latched))) != data[3]:
            self.errors.crc += 1
            return None
        return self._apply(int.from_bytes(data[:2], "little"), Flag(data[2]), t_s)

    def _apply(self, seq: int, flags: Flag, t_s: float | None) -> AppliedSetpoint:
        last = self.last_applied
        if last is not None and not self.stopped and seq != (last.seq + 1) & 0xFFFF:
            self.errors.seq_gap += 1
        raw = b"".join(self._latched)
        wheels = tuple(int.from_bytes(raw[2 * i:2 * i + 2], "little", signed=True)
                       for i in range(self.n_wheels))
        applied = AppliedSetpoint(seq, flags, wheels)
        if flags & Flag.ENABLE:
            self.stopped = False
        self.last_applied, self.applied_count = applied, self.applied_count + 1
        self.output_lsb = (0,) * self.n_wheels if self.stopped else applied.output_lsb
        self.watchdog_expired = False
        self._last_valid_s = t_s
        return applied

    def _stop(self, data: bytes) -> None:
        if len(data) != 1:
            self.errors.bad_length += 1
        # Any frame on the STOP id stops the motors, whatever its length or code.
        code = data[0] if data else int(StopReason.EMERGENCY)
        self.stop_reason = enum_value("StopReason", code)
        self.stopped = True
        self.stop_count += 1
        self.output_lsb = (0,) * self.n_wheels

    def check_watchdog(self, now_s: float) -> bool:
        """Zero the motors if no valid SYNC for WATCHDOG_MS before ``now_s``; True if expired.

        Armed by the first valid SYNC fed with ``t_s``; not counted while stopped.
        """
        if self._last_valid_s is None or self.watchdog_expired or self.stopped:
            return self.watchdog_expired
        if (now_s - self._last_valid_s) * 1000.0 > WATCHDOG_MS:
            self.watchdog_expired = True
            self.watchdog_trips += 1
            self.output_lsb = (0,) * self.n_wheels
        return self.watchdog_expired

    def _state(self) -> tuple[ReceiverState, StatusFlag]:
        bits = StatusFlag(0)
        last = self.last_applied
        if last and last.flags & Flag.ENABLE and not self.stopped and not self.watchdog_expired:
            bits |= StatusFlag.ENABLED
        bits |= StatusFlag.WATCHDOG if self.watchdog_expired else 0
        bits |= StatusFlag.STOPPED if self.stopped else 0
        return (ReceiverState.ARMED if bits & StatusFlag.ENABLED else ReceiverState.DISARMED), bits

    def status(self, errors: ErrorFlag = ErrorFlag(0), boot_id: int = 0) -> StatusState:
        """The STATUS STATE page this receiver would send now (no session: it has no handshake)."""
        state, bits = self._state()
        return StatusState(state, bits, errors, boot_id, 0)

    def faults(self) -> StatusFaults:
        """The STATUS FAULTS page this receiver would send now (its counters mod 65536)."""
        return StatusFaults(self._state()[0], self.watchdog_trips & 0xFFFF, 0, self.errors.rejected & 0xFFFF)
