"""The trace port of the lm3s6965evb firmware (``firmware/lm3s6965evb/trace.h``): 16-byte records
read off its UART1, turned into the emulator's CSV rows and summary line.

Records (little-endian): TICK ``A1 state seq:u16 tick:u32 w0..w3:i16`` once per tick (MORE ``A2``
with w4..w7 after it beyond 4 wheels), BOOT ``B0`` first, then after the host's halt command the
final counters in VALUE ``C0`` records and END ``E0``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from .codes import ReceiverState
from .emulator import EmulatorError
from .qemu_link import LinkStats
from .receiver_types import COUNTER_NAMES

RECORD_BYTES = 16
TICK, MORE, BOOT, VALUE, END = 0xA1, 0xA2, 0xB0, 0xC0, 0xE0
TRACE_VERSION = 1
# the board's counters (main.c, report()), then the receiver's omni_rx_counters_t in its order
BOARD_VALUES = ("ticks", "overruns", "rx_bytes", "rx_frames", "rx_errors", "tx_frames",
                "dropped", "state")
VALUE_NAMES = BOARD_VALUES + COUNTER_NAMES


def halt_command(tick: int) -> bytes:
    """Halt before ``tick`` runs (0: at the next tick)."""
    return b"H" + struct.pack("<I", tick)


@dataclass(frozen=True)
class Boot:
    version: int
    wheels: int
    modes: int
    rate_mhz: int
    boot_id: int
    accel_step_lsb: int
    values: int


@dataclass(frozen=True)
class TickRow:
    """One firmware tick: its number, the receiver's state and seq, the applied output (LSB)."""

    tick: int
    state: int
    seq: int
    wheel_lsb: tuple[int, ...]

    def csv(self, rate_mhz: int) -> str:
        """``t_ns,state,seq,w0,...`` with t_ns = tick x the nominal period."""
        try:
            state = ReceiverState(self.state).name
        except ValueError:
            state = str(self.state)
        return ",".join([str(self.tick * 10**12 // rate_mhz), state, str(self.seq),
                         *map(str, self.wheel_lsb)]) + "\n"


@dataclass
class RecordReader:
    """Parses the byte stream of the trace port, any chunking; ``feed`` returns the new ticks."""

    wheels: int
    boot: Boot | None = None
    values: dict[str, int] = field(default_factory=dict)
    ended: bool = False
    gaps: int = 0           # ticks missing between two TICK records
    _buf: bytes = b""
    _pending: TickRow | None = None
    _raw_values: dict[int, int] = field(default_factory=dict)
    _last_tick: int | None = None

    def feed(self, data: bytes) -> list[TickRow]:
        self._buf += data
        rows: list[TickRow] = []
        while len(self._buf) >= RECORD_BYTES:
            record, self._buf = self._buf[:RECORD_BYTES], self._buf[RECORD_BYTES:]
            row = self._record(record)
            if row is not None:
                rows.append(row)
        return rows

    def _record(self, r: bytes) -> TickRow | None:
        kind = r[0]
        if self.boot is None and kind != BOOT:
            raise EmulatorError(f"emulate: the trace port sent 0x{kind:02x} before its BOOT record",
                                code=1)
        if kind == TICK:
            return self._tick(r)
        if kind == MORE and self._pending is not None:
            row, self._pending = self._pending, None
            more = struct.unpack_from("<4h", r, 8)[:self.wheels - 4]
            return TickRow(row.tick, row.state, row.seq, row.wheel_lsb + more)
        if kind == BOOT and self.boot is None:
            self.boot = Boot(*struct.unpack_from("<BBBIIHB", r, 1))
            return None
        if kind == VALUE:
            first, total = r[1], r[2]
            for i, v in enumerate(struct.unpack_from("<3I", r, 4)):
                if first + i < total:
                    self._raw_values[first + i] = v
            return None
        if kind == END:
            self._end()
            return None
        raise EmulatorError(f"emulate: the trace port sent an unknown record {r.hex()}", code=1)

    def _tick(self, r: bytes) -> TickRow | None:
        state, seq, tick = struct.unpack_from("<BHI", r, 1)
        if self._last_tick is not None:
            self.gaps += (tick - self._last_tick - 1) % (1 << 32)
        self._last_tick = tick
        wheels = struct.unpack_from("<4h", r, 8)[:self.wheels]
        row = TickRow(tick, state, seq, wheels)
        if self.wheels > 4:
            self._pending = row
            return None
        return row

    def _end(self) -> None:
        if sorted(self._raw_values) != list(range(len(VALUE_NAMES))):
            raise EmulatorError(f"emulate: the firmware reported {len(self._raw_values)} counters, "
                                f"this emulator reads {len(VALUE_NAMES)} (fix: the firmware and "
                                f"firmware_protocol must come from the same version)", code=1)
        self.values = {name: self._raw_values[i] for i, name in enumerate(VALUE_NAMES)}
        self.ended = True


def check_boot(boot: Boot, wheels: int, rate_mhz: int, accel_step_lsb: int) -> None:
    """The firmware that booted is the one built for this configuration."""
    want = (TRACE_VERSION, wheels, rate_mhz, accel_step_lsb, len(VALUE_NAMES))
    got = (boot.version, boot.wheels, boot.rate_mhz, boot.accel_step_lsb, boot.values)
    if want != got:
        raise EmulatorError(f"emulate: the firmware booted with (trace version, wheels, rate mHz, "
                            f"accel step, counters) {got}, not {want} (fix: clear the build cache)",
                            code=1)


def summary(values: dict[str, int], log_rows: int, gaps: int, link: LinkStats) -> str:
    """The emulator's summary line, with the x86 target's names: the firmware's counters, the
    relay's (``tx dropped``, ``hangups``) and the rows this side logged."""
    v = values
    head = (f"emulator: ticks {v['ticks']}, applied {v['applied']}, ramp ticks {v['ramp_ticks']}, "
            f"watchdog trips {v['watchdog_trips']}, stops {v['stops']}, "
            f"emergencies {v['emergencies']}, state {ReceiverState(v['state']).name}, "
            f"missed expirations {v['overruns']}, log rows {log_rows}, "
            f"dropped rows {max(v['dropped'], gaps)}, rx frames {v['rx_frames']}, "
            f"rx bytes {v['rx_bytes']}, tx frames {v['tx_frames']}, tx dropped {link.tx_dropped}, "
            f"link errors {v['rx_errors']}, hangups {link.hangups}, ")
    errors = ("crc", "missing", "bad_frame", "serial", "wrong_count", "rejected_rows", "overflow",
              "seq_gaps", "duplicates", "overwritten", "ignored", "holes", "underruns",
              "config_errors", "queued_pieces", "rejected_pieces", "broken_pieces", "skipped_pieces")
    return head + "errors: " + ", ".join(f"{name} {v[name]}" for name in errors)
