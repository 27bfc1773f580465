"""The native protocol's handshake: CONFIG out, the firmware's STATUS echo back, before any ENABLE.

The host sends CONTROL SESSION + CONFIG_A + CONFIG_B (CAN B+7, serial type 0x05):
a session id it draws for this handshake (1..65535), the table's wheel count,
scale (as binary32), rate (mHz), the accel step per tick in LSB at the motor
(``floor(max_wheel_accel * gear_ratio / (rate * scale))``, at least 1) and the
mode, then waits (bounded) for ECHO_A + ECHO_B and the STATE page that echoes the
session (protocol 3).  A mismatch is bad input naming ours and the firmware's value
(exit 2); no answer is exit 1 naming ``--no-handshake`` (live mode, what firmware
of protocol 1 expects); a firmware of another protocol version is exit 1 naming it
(PROTOCOL.md section 10: a protocol-2 firmware cannot say that it rebooted, so the
host does not stream to it confirmed).  Without an asked mode the host asks for
buffered and falls back to live when the firmware says it supports only live.
"""

from __future__ import annotations

import random
import struct
import time
from dataclasses import dataclass
from typing import Any

import firmware_protocol as fp
from firmware_protocol import dumps

from .defaults import DEFAULT_HANDSHAKE_MS
from .errors import FirmwareError, InputError, ModeRefused
from .statusreader import StatusReader
from .tableview import StreamTable
from .transport.base import Transport

MODES = {"live": fp.Mode.LIVE, "buffered": fp.Mode.BUFFERED, "segments": fp.Mode.SEGMENTS}


def accel_step_lsb(table: StreamTable) -> int:
    """The robot's wheel-acceleration limit as LSB per tick at the motor, rounded down, >= 1."""
    robot = table.robot
    return dumps.accel_step_lsb(robot.max_wheel_accel_radps2, robot.gear_ratio, table.rate_hz,
                                table.scale_radps_per_lsb)


def scale_f32(scale: float) -> float:
    """The scale as the binary32 value the wire carries (what the firmware compares)."""
    return float(struct.unpack("<f", struct.pack("<f", scale))[0])


def control_frame(transport_kind: str, base_id: int, op: Any, seq: int = 0) -> Any:
    """One CONTROL frame for the link: a raw CAN frame record (B+7) or a serial frame (type 0x05)."""
    if transport_kind == "serial":
        return fp.encode_serial_multiplexed(seq % 65536, op)
    return fp.can_frame_record(*fp.encode_can_frame(op, base_id))


@dataclass(frozen=True)
class Handshake:
    """The agreed configuration: the mode, and what the firmware said about itself."""

    mode: fp.Mode
    version: int
    modes: fp.Mode
    wheels: int
    rate_hz: float
    scale_radps_per_lsb: float
    accel_step_lsb: int
    firmware_accel_step_lsb: int
    elapsed_ms: float
    session_id: int = 0  # the session this handshake opened (echoed in the firmware's STATE pages)
    boot_id: int = 0     # the firmware's boot id at the handshake

    @property
    def buffered(self) -> bool:
        return self.mode == fp.Mode.BUFFERED

    def line(self) -> str:
        supports = ", ".join(m.name.lower() for m in fp.Mode if m & self.modes and m.name)
        return (f"handshake      firmware protocol {self.version}: {self.wheels} wheels, "
                f"{self.scale_radps_per_lsb:g} rad/s per LSB, {self.rate_hz:g} Hz, accel step "
                f"{self.accel_step_lsb} <= {self.firmware_accel_step_lsb} LSB/tick; mode "
                f"{self.mode.name.lower() if self.mode.name else self.mode} (supports {supports}); "
                f"answered in {self.elapsed_ms:.1f} ms")


def _mode_name(mode: int) -> str:
    return " and ".join(m.name.lower() for m in fp.Mode if m & mode and m.name) or "none"


def _ask(transport: Transport, reader: StatusReader, base_id: int, ops: tuple[Any, ...], timeout_s: float,
         sent: list[tuple[Any, int]]) -> tuple[fp.StatusEchoA, fp.StatusEchoB, fp.StatusState | None] | None:
    """Send one CONFIG (SESSION, CONFIG_A, CONFIG_B); the echo and the STATE page right after it
    (None from a firmware that sends none in time), or None when no echo arrives within ``timeout_s``."""
    tick = tuple(control_frame(transport.kind, base_id, op) for op in ops)
    reader.drain()  # what queued since the link opened: the echo must not come in behind it
    transport.send_tick(tick)
    sent.append((tick, time.perf_counter_ns()))
    end = time.monotonic() + timeout_s
    echo_a: fp.StatusEchoA | None = None
    echo: tuple[fp.StatusEchoA, fp.StatusEchoB] | None = None
    while (left := end - time.monotonic()) > 0:
        for page in reader.poll(min(left, 0.01)):
            if isinstance(page, fp.StatusEchoA):
                echo_a, echo = page, None
            elif isinstance(page, fp.StatusEchoB) and echo_a is not None:
                echo = (echo_a, page)
                if echo_a.version != fp.PROTOCOL_VERSION:
                    return echo_a, page, None  # another protocol: its STATE pages read otherwise
            elif isinstance(page, fp.StatusState) and echo is not None:
                return echo[0], echo[1], page
    return None if echo is None else (echo[0], echo[1], None)


def run_handshake(transport: Transport, reader: StatusReader, table: StreamTable, base_id: int,
                  mode: str | None, timeout_s: float,
                  sent: list[tuple[Any, int]] | None = None) -> Handshake:
    """CONFIG and its echo.  ``mode`` is ``"live"``, ``"buffered"``, ``"segments"`` or None
    (buffered if the firmware has it); ``sent`` receives each tick sent with its send time (for the log).
    Raises :class:`InputError` (exit 2) on a mismatch (:class:`ModeRefused` when only the mode
    differs) and :class:`FirmwareError` (exit 1) when
    the firmware does not answer or is busy."""
    sent = [] if sent is None else sent
    t0 = time.monotonic()
    ours_scale = scale_f32(table.scale_radps_per_lsb)
    rate_mhz = int(round(table.rate_hz * 1000))
    step = accel_step_lsb(table)
    wanted = MODES[mode] if mode else fp.Mode.BUFFERED
    for attempt in range(2):
        token, session = random.randrange(256), random.randrange(1, 0x10000)
        ops = (fp.ControlSession(token, session), fp.ControlConfigA(token, table.n_wheels, wanted, rate_mhz),
               fp.ControlConfigB(token, step, ours_scale))
        echo = _ask(transport, reader, base_id, ops, timeout_s, sent)
        if echo is None:
            raise FirmwareError(
                f"{transport.description}: no handshake answer from the firmware within "
                f"{timeout_s * 1000:g} ms (sent CONFIG: {table.n_wheels} wheels, "
                f"{table.rate_hz:g} Hz, {ours_scale:g} rad/s per LSB); for firmware of protocol 1 "
                "stream with --no-handshake (live mode), or raise --handshake-ms")
        echo_a, echo_b, state = echo
        _check_version(transport, echo_a)
        result = fp.ConfigResult(int(echo_b.result))
        if result == fp.ConfigResult.MODE and mode is None and attempt == 0 \
                and echo_a.modes & fp.Mode.LIVE:
            wanted = fp.Mode.LIVE  # firmware without a ring: live, as protocol 1
            continue
        if result:
            _refuse(result, table, ours_scale, rate_mhz, step, wanted, echo_a, echo_b)
        if state is None or state.session != session:
            raise FirmwareError(f"handshake: the firmware accepted CONFIG but its STATE page "
                                f"{'did not come' if state is None else f'names session {state.session}'}"
                                f" (ours {session}); stream again")
        return Handshake(mode=wanted, version=echo_a.version, modes=fp.Mode(int(echo_a.modes)),
                         wheels=echo_a.wheels, rate_hz=echo_a.rate_mhz / 1000.0,
                         scale_radps_per_lsb=echo_b.scale, accel_step_lsb=step,
                         firmware_accel_step_lsb=echo_b.accel_step,
                         elapsed_ms=(time.monotonic() - t0) * 1000, session_id=session,
                         boot_id=state.boot_id)
    raise FirmwareError("handshake: the firmware refused both modes")  # not reached: see above


def _check_version(transport: Transport, echo_a: fp.StatusEchoA) -> None:
    """A firmware of another protocol version: FirmwareError (exit 1) naming it (PROTOCOL.md 10)."""
    if echo_a.version == fp.PROTOCOL_VERSION:
        return
    raise FirmwareError(
        f"{transport.description}: the firmware speaks protocol {echo_a.version}, this host protocol "
        f"{fp.PROTOCOL_VERSION} (a firmware that reports no boot id and no session cannot say that it "
        "rebooted, so the host streams nothing it cannot confirm): update the firmware to "
        f"omni_receiver.h of protocol {fp.PROTOCOL_VERSION}, or stream with --no-handshake (live, "
        "unconfirmed)")


def _refuse(result: fp.ConfigResult, table: StreamTable, ours_scale: float, rate_mhz: int,
            step: int, wanted: fp.Mode, echo_a: fp.StatusEchoA, echo_b: fp.StatusEchoB) -> None:
    """Raise for a non-zero ConfigResult: InputError naming both values, or FirmwareError."""
    if result & fp.ConfigResult.LATCHED:
        raise FirmwareError("handshake: an EMERGENCY stop latched the firmware; it is released by a "
                            "STOP of reason 0..2 followed by a new handshake (PROTOCOL.md 5.2): make "
                            "sure the base is safe, then release it")
    if result & fp.ConfigResult.BUSY:
        raise FirmwareError("handshake: the firmware is busy with another session (driving, playing "
                            "or ramping out); wait for it to stop, then stream again")
    if result & fp.ConfigResult.INCOMPLETE:
        raise FirmwareError("handshake: the firmware saw CONFIG_B without its CONFIG_A (a frame "
                            "was lost); stream again")
    diffs = []
    if result & fp.ConfigResult.WHEELS:
        diffs.append(f"wheel count: ours {table.n_wheels}, the firmware's {echo_a.wheels}")
    if result & fp.ConfigResult.SCALE:
        diffs.append(f"scale: ours {ours_scale:g} rad/s per LSB, the firmware's {echo_b.scale:g}")
    if result & fp.ConfigResult.RATE:
        diffs.append(f"rate: ours {rate_mhz / 1000:g} Hz, the firmware's {echo_a.rate_mhz / 1000:g} Hz")
    if result & fp.ConfigResult.ACCEL:
        diffs.append(f"accel step: ours {step} LSB/tick (the robot's max_wheel_accel), the "
                     f"firmware's {echo_b.accel_step} (ours must not exceed it)")
    if result & fp.ConfigResult.MODE:
        diffs.append(f"mode: ours {_mode_name(wanted)}, the firmware supports "
                     f"{_mode_name(int(echo_a.modes))}")
    error = (ModeRefused if result == fp.ConfigResult.MODE else InputError)(
        "the firmware's configuration differs from the table's: " + "; ".join(diffs),
        source="handshake", fix="stream a table planned for this base (robot, [stream] rate_hz, "
                                "scale), configure the firmware to match, or pick the firmware's mode with {mode}")
    if isinstance(error, ModeRefused):
        error.supported = int(echo_a.modes)
    raise error
