"""Event scripts for the receiver cross-test: what a host and a bus deliver to the firmware, as
lines the C driver (tests/c/omni_rx_driver.c) reads and the Python twin replays."""

from __future__ import annotations

import dataclasses
import random
import struct
from collections.abc import Iterable, Sequence

from firmware_protocol import (ControlConfigA, ControlConfigB, ControlHold, ControlPlay, ControlSession, Mode,
                               SerialControl, encode_can_frame, encode_can_stop, encode_can_tick,
                               encode_serial_frame, encode_serial_setpoint, encode_serial_stop)
from firmware_protocol.receiver import Receiver, ReceiverConfig

Event = tuple


def scale_bits(scale: float) -> int:
    return struct.unpack("<I", struct.pack("<f", scale))[0]


def driver_args(cfg: ReceiverConfig) -> list[str]:
    return [str(cfg.wheels), hex(cfg.base_id), str(cfg.accel_step_lsb), str(cfg.rate_mhz),
            hex(scale_bits(cfg.scale_radps_per_lsb)), str(int(cfg.modes)), str(cfg.boot_id)]


def script_text(events: Iterable[Event]) -> str:
    lines = []
    for e in events:
        if e[0] == "can":
            _, can_id, ext, rtr, dlc, data = e
            lines.append(f"can {can_id:x} {int(ext)} {int(rtr)} {dlc} {data.hex() or '-'}")
        elif e[0] == "serial":
            lines.append(f"serial {e[1].hex()}")
        elif e[0] == "err":
            lines.append(f"err {e[1]}")
        elif e[0] == "boot":
            lines.append(f"boot {e[1]}")
        else:
            lines.append("tick")
    return "\n".join(lines) + "\n"


def python_trace(cfg: ReceiverConfig, events: Iterable[Event], buffer_rows: int = 256,
                 segment_pieces: int = 16) -> list[str]:
    rx, out = Receiver(cfg, buffer_rows, segment_pieces), []
    for e in events:
        if e[0] == "can":
            rx.feed_can(*e[1:])
        elif e[0] == "serial":
            rx.feed_serial(e[1])
        elif e[0] == "err":
            rx.report_errors(e[1])
        elif e[0] == "boot":  # a restart: everything but the configuration is lost
            rx = Receiver(dataclasses.replace(cfg, boot_id=e[1]), buffer_rows, segment_pieces)
        else:
            rx.tick()
            s = rx.snapshot()
            out.append(f"T {s.ticks} {s.state.name} {s.seq} {int(s.mode)} {int(s.status)} {int(s.playing)} "
                       f"{s.play} {s.level} {s.session} |" + "".join(f" {w}" for w in s.wheel_lsb) + " |"
                       + "".join(f" {c}" for c in s.counters))
            while (frame := rx.poll_can_tx()) is not None:
                out.append(f"TXC {frame[0]:x} {frame[1].hex()}")
            while frame := rx.poll_serial_tx():
                out.append(f"TXS {frame.hex()}")
    return out


def outputs(trace: Sequence[str]) -> list[tuple[str, tuple[int, ...]]]:
    """(state, applied outputs) of every tick line of a trace."""
    rows = []
    for line in trace:
        if line.startswith("T "):
            head, wheels, _ = line.split("|")
            rows.append((head.split()[2], tuple(int(w) for w in wheels.split())))
    return rows


# ---- building blocks ---------------------------------------------------------------------

def can(frames: Iterable[tuple[int, bytes]]) -> list[Event]:
    return [("can", i, False, False, len(d), d) for i, d in frames]


def can_tick(cfg: ReceiverConfig, wheels: Sequence[int], seq: int, flags: int) -> list[Event]:
    return can(encode_can_tick(list(wheels), seq, flags, cfg.base_id))


def serial_tick(wheels: Sequence[int], seq: int, flags: int) -> list[Event]:
    return [("serial", encode_serial_setpoint(seq, flags, list(wheels)))]


def control(cfg: ReceiverConfig, op: object, link: str = "can") -> list[Event]:
    if link == "can":
        return can([encode_can_frame(op, cfg.base_id)])
    return [("serial", encode_serial_frame(SerialControl(0, op)))]


def config(cfg: ReceiverConfig, mode: Mode, link: str = "can", token: int = 7, session: int = 0x5E55,
           **override) -> list[Event]:
    """SESSION + CONFIG_A + CONFIG_B of the host's robot (``override`` changes wheels, rate_mhz,
    accel_step, scale; ``session=None`` leaves the SESSION frame out, as a protocol-2 host does)."""
    a = ControlConfigA(token, override.get("wheels", cfg.wheels), mode, override.get("rate_mhz", cfg.rate_mhz))
    b = ControlConfigB(token, override.get("accel_step", cfg.accel_step_lsb),
                       override.get("scale", cfg.scale_radps_per_lsb))
    first = [] if session is None else control(cfg, ControlSession(token, session), link)
    return first + control(cfg, a, link) + control(cfg, b, link)


def stop(cfg: ReceiverConfig, reason: int, link: str = "can", seq: int = 0) -> list[Event]:
    if link == "can":
        return can([encode_can_stop(reason, cfg.base_id)])
    return [("serial", encode_serial_stop(seq, reason))]


def ticks(k: int) -> list[Event]:
    return [("tick",)] * k


def boot(boot_id: int) -> list[Event]:
    """The firmware restarts (reset, power cycle) with a new boot id; the host knows nothing of it."""
    return [("boot", boot_id)]


def ramp_table(n_wheels: int, rows: int, step: int, seed: int) -> list[list[int]]:
    """Rows whose values change by at most ``step`` per row (what a planned table does)."""
    rng = random.Random(seed)
    row, table = [0] * n_wheels, []
    for _ in range(rows):
        row = [max(-30000, min(30000, v + rng.randint(-step, step))) for v in row]
        table.append(row)
    return table


PLAY, HOLD = ControlPlay(), ControlHold()
