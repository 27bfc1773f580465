"""PROTOCOL.md, generated from ``definition`` and ``templates/PROTOCOL.md.in``.

Tables (frames byte by byte, codes, CRC parameters), worked examples and bus-load
figures are computed here with the codec itself, so the doc cannot disagree with it.
"""

from __future__ import annotations

import string
from importlib import resources

from .busload import (buffered_refill_can_load, busload_report, can_frame_bits, native_can_dlcs, native_can_load,
                      serial_frame_bytes, serial_load, status_pages_per_s)
from .cobs import cobs_decode
from .codec import encode_can_tick
from .crc import crc8, crc16_ccitt_false
from .definition import (INT16_MAX, INT16_MIN, CAN_MESSAGES, CRC8, CRC16, CRC_CHECK_INPUT, DEFAULT_BASE_ID,
                         DEFAULT_CAN_BITRATE, DEFAULT_SCALE_RADPS_PER_LSB, DEFAULT_SERIAL_BAUD,
                         MAX_WHEELS, MEANINGS,
                         PROTOCOL_VERSION, SERIAL_CRC_SIZE, SERIAL_MAX_DECODED, SERIAL_MAX_ENCODED,
                         SERIAL_MESSAGES, WATCHDOG_MS, CanMessage, Field, Flag, SerialMessage, Variant)
from .definition import (BUFFER_ROWS, COUNTERS_EVERY, END_WAIT_MS, REFILL_BURST_ROWS, REFILL_ROWS_PER_TICK, SEQ_WINDOW,
                         SEGMENT_RING_PIECES, SERIAL_MAX_FRAME, START_ROWS, STATUS_PERIOD_MS)
from .gen_c import CODE_ENUMS, ENUM_PREFIXES
from .receiver_types import ms_ticks
from .serial import encode_serial_setpoint

NOTICE = "GENERATED FILE - do not edit. Regenerate with `python -m firmware_protocol generate`."
EXAMPLE_SEQ = 1234
EXAMPLE_WHEELS_RADPS = (1.0, -2.5, 0.37)


def _hex(data: bytes) -> str:
    return " ".join(f"{b:02X}" for b in data)


def _bytes_range(at: int, size: int) -> str:
    return str(at) if size == 1 else f"{at}..{at + size - 1}"


def _field_rows(fields: tuple[Field, ...], start: int) -> list[str]:
    rows, at = [], start
    for f in fields:
        for i, name in enumerate(f.element_names()):
            rows.append(f"| {_bytes_range(at, f.wire.size)} | {name} | {f.wire.name} | {f.doc} |")
            at += f.wire.size
    return rows


def _variant_tables(message: str, variants: tuple[Variant, ...], selector: str, enum_name: str,
                    start: int, level: str) -> list[str]:
    parts = []
    for v in variants:
        rows = [f"| {start} | {selector} | u8 | {int(v.code)} ({enum_name} {v.name}) |",
                *_field_rows(v.fields, start + 1)]
        parts += [f"{level} {message} {v.name} ({selector} {int(v.code)}, {v.size} bytes)", "", v.doc, "",
                  "| byte | field | type | meaning |", "|---|---|---|---|", *rows, ""]
    return parts


def _can_frames() -> str:
    parts = []
    for m in CAN_MESSAGES:
        arrow = "host -> firmware" if m.sender == "HOST" else "firmware -> host"
        dlc = f"DLC {m.dlc}" if not m.variants or m.fixed_dlc else f"DLC 1..{m.dlc}"
        parts += [f"### {m.name} (id B+{m.id_offset}, {dlc}, {arrow})", "", m.doc, ""]
        if m.variants:
            parts += _variant_tables(m.name, m.variants, m.selector, m.selector_enum, 0, "####")
        else:
            parts += ["| byte | field | type | meaning |", "|---|---|---|---|", *_field_rows(m.fields, 0), ""]
    return "\n".join(parts).rstrip()


def _can_summary() -> str:
    return "\n".join(f"| B+{m.id_offset} (0x{DEFAULT_BASE_ID + m.id_offset:03X}) | {m.name} | "
                     f"{m.dlc if not m.variants or m.fixed_dlc else f'1..{m.dlc}'} | "
                     f"{_direction(m)} | {m.doc} |" for m in CAN_MESSAGES)


def _direction(m: CanMessage | SerialMessage) -> str:
    return "host -> firmware" if m.sender == "HOST" else "firmware -> host"


def _enum_tables() -> str:
    parts = []
    for enum_type, prefix in ENUM_PREFIXES:
        is_bits = enum_type not in CODE_ENUMS
        parts += [f"**{enum_type.__name__}** ({'bit set' if is_bits else 'code'}, u8; C: `{prefix}*`)", "",
                  "| value | name | meaning |", "|---|---|---|"]
        parts += [f"| {'0x%02X' % int(m) if is_bits else int(m)} | {m.name} | {MEANINGS[enum_type][str(m.name)]} |"
                  for m in enum_type]
        parts += ["", "Bits not listed are reserved: sent as 0, ignored on receipt." if is_bits
                  else "Other codes are reserved.", ""]
    return "\n".join(parts).rstrip()


def _example_lsb() -> list[int]:
    return [round(v / DEFAULT_SCALE_RADPS_PER_LSB) for v in EXAMPLE_WHEELS_RADPS]


def _can_example() -> str:
    setpoint, sync = encode_can_tick(_example_lsb(), EXAMPLE_SEQ, Flag.ENABLE)
    span = setpoint[1] + sync[1][:3]
    return "\n".join([
        "```",
        f"id 0x{setpoint[0]:03X} SETPOINT_0_3  DLC 8: {_hex(setpoint[1])}",
        f"id 0x{sync[0]:03X} SYNC          DLC 4: {_hex(sync[1])}",
        f"CRC-8 input (setpoint payload + SYNC bytes 0..2): {_hex(span)}",
        f"CRC-8 = 0x{crc8(span):02X} = SYNC byte 3",
        "```"])


def _serial_summary() -> str:
    def length(m: SerialMessage) -> str:
        if m.variants:
            sizes = sorted({m.variant_size(v) for v in m.variants})
            return " or ".join(map(str, sizes)) + f" (3 + the {m.name} bytes + 2)"
        return f"{m.fixed_size} + 2n + {SERIAL_CRC_SIZE} (n = 1..{MAX_WHEELS})" if m.array else str(m.size(0))

    rows = [f"| 0x{m.type_code:02X} | {m.name} | {_direction(m)} | {length(m)} |" for m in SERIAL_MESSAGES]
    return "\n".join(rows + ["| 0x02 | reserved | | |"])


def _serial_frames() -> str:
    parts = []
    for m in SERIAL_MESSAGES:
        rows = ["| 0 | type | u8 | 0x%02X |" % m.type_code, f"| 1..2 | seq | u16 | {m.seq_doc} |",
                *_field_rows(m.fields, 3)]
        if m.variants:
            rows.append(f"| 3 .. L-3 | {m.selector} and fields | | one {m.name} variant, byte for byte as on CAN "
                        f"(section 3: {', '.join(v.name for v in m.variants)}) |")
            rows.append("| L-2 .. L-1 | crc16 | u16 | L = 3 + the variant's length + 2 |")
        elif m.array:
            rows.append(f"| {m.fixed_size} .. {m.fixed_size - 1} + 2n | {m.array.name}0 .. {m.array.name}(n-1) | "
                        f"i16 each | {m.array.doc} |")
            rows.append(f"| L-2 .. L-1 | crc16 | u16 | L = {m.fixed_size} + 2n + 2 |")
        else:
            rows.append(f"| {m.fixed_size}..{m.fixed_size + 1} | crc16 | u16 | L = {m.size(0)} |")
        parts += [f"### Serial {m.name} (type 0x{m.type_code:02X}, {_direction(m)})", "", m.doc, "",
                  "| bytes | field | type | meaning |", "|---|---|---|---|", *rows, ""]
    return "\n".join(parts).rstrip()


def _serial_example() -> str:
    wire = encode_serial_setpoint(EXAMPLE_SEQ, Flag.ENABLE, _example_lsb())
    decoded = cobs_decode(wire[1:-1])
    body = decoded[:-SERIAL_CRC_SIZE]
    return "\n".join([
        "```",
        f"decoded, before the CRC: {_hex(body)}",
        f"   type 01, seq {_hex(body[1:3])}, flags 01, n 03, wheels {_hex(body[5:])}",
        f"CRC-16/CCITT-FALSE = 0x{crc16_ccitt_false(body):04X} -> appended LE: {_hex(decoded[-2:])}",
        f"0x00, COBS-encoded, 0x00 (on the wire, {len(wire)} bytes): {_hex(wire)}",
        "```"])


def _crc_table() -> str:
    rows = []
    for spec in (CRC8, CRC16):
        digits = spec.width // 4
        rows.append(f"| {spec.name} | {spec.width} | 0x{spec.poly:0{digits}X} | 0x{spec.init:0{digits}X} | "
                    f"{'yes' if spec.refin else 'no'} | {'yes' if spec.refout else 'no'} | "
                    f"0x{spec.xorout:0{digits}X} | 0x{spec.check:0{digits}X} |")
    return "\n".join(rows)


def _crc_code() -> str:
    assert crc8(CRC_CHECK_INPUT) == CRC8.check and crc16_ccitt_false(CRC_CHECK_INPUT) == CRC16.check
    ff, zero = bytes((0xFF,)), bytes(1)
    return "\n".join([
        "Both are MSB-first with no reflection: for each byte, XOR it into the top of the register,",
        "then 8 times shift left and XOR the polynomial when the bit shifted out was 1",
        "(`omni_crc8_update`, `omni_crc16_update` in the header). CRC-8 protects a CAN tick (the CAN",
        "frames' own CRC-15 cannot tell that a setpoint frame belongs to another tick); CRC-16 protects a",
        f"serial frame and is sent little-endian. More test vectors: CRC-8 of 00 is 0x{crc8(zero):02X}, of FF",
        f"is 0x{crc8(ff):02X}; CRC-16 of the empty string is 0x{crc16_ccitt_false(b''):04X}, of 00 is "
        f"0x{crc16_ccitt_false(zero):04X}."])


def _busload_table() -> str:
    rows = ["| link | wheels | rate | bits per tick (worst) | capacity | worst-case load | nominal load |",
            "|---|---|---|---|---|---|---|"]
    for n_wheels in (3, 4, 8):
        bits = sum(can_frame_bits(d) for d in native_can_dlcs(n_wheels))
        for bitrate in (1_000_000, 500_000):
            load = native_can_load(n_wheels, 1000, bitrate)
            rows.append(f"| CAN | {n_wheels} | 1 kHz | {bits} | {bitrate // 1000} kbit/s | "
                        f"{100 * load.load:.1f} % | {100 * load.nominal_load:.1f} % |")
    for n_wheels in (3, 4, 8):
        bits = serial_frame_bytes(n_wheels) * 10
        for baud in (1_000_000, 115_200):
            load = serial_load(n_wheels, 1000, baud)
            rows.append(f"| serial | {n_wheels} | 1 kHz | {bits} ({serial_frame_bytes(n_wheels)} bytes) | "
                        f"{baud} baud | {100 * load.load:.1f} % | {100 * load.nominal_load:.1f} % |")
    for n_wheels in (3, 4, 8):
        refill = buffered_refill_can_load(n_wheels, 1000, 1_000_000)
        rows.append(f"| CAN, buffered refill ({REFILL_ROWS_PER_TICK} rows/tick) + STATUS | {n_wheels} | 1 kHz | "
                    f"{REFILL_ROWS_PER_TICK} x {sum(can_frame_bits(d) for d in native_can_dlcs(n_wheels))} | "
                    f"1000 kbit/s | {100 * refill.load:.1f} % | {100 * refill.nominal_load:.1f} % |")
    feedback = native_can_load(4, 1000, 1_000_000, feedback_rate_hz=100)
    rows += ["", f"With the firmware sending FEEDBACK_0_3 + STATUS at 100 Hz on the same bus, 4 wheels at "
             f"1 kHz on 1 Mbit/s: {100 * feedback.load:.1f} % worst case. A load above 100 % cannot be "
             "sent at that rate; keep CAN below about 50 % to leave room for other nodes and retransmissions."]
    return "\n".join(rows)


RING_SLOT_BYTES = 28  # sizeof(omni_rx_slot_t) on a 32-bit MCU (tests/test_receiver_builds.py bounds it)
SEG_SLOT_BYTES = 32  # sizeof(omni_rx_seg_slot_t) on a 32-bit MCU (tests/test_receiver_builds.py checks it)
SEG_WHEEL_BYTES = 44  # the rest of the segments RAM per wheel (tests/test_receiver_builds.py checks it)


def _segment_figures() -> dict[str, str]:
    """Frames and bits of a piece of each degree, the STATUS direction of a UART: from the encoders."""
    from .segload import SERIAL_STATUS_BYTES, segment_status_pages_per_s, status_serial_load
    from .segments import Piece
    from .segstream import encode_segment_can, encode_segment_serial
    pieces = [Piece(10, tuple(range(1, d + 2)), (1,) * d) for d in range(4)]
    can = [encode_segment_can(0, 0, 0, p) for p in pieces]
    return dict(
        seg_ring_max=str(SEGMENT_RING_PIECES), seg_slot_bytes=str(SEG_SLOT_BYTES),
        seg_wheel_bytes=str(SEG_WHEEL_BYTES),
        seg_can_frames=", ".join(str(len(c)) for c in can),
        seg_can_bits=", ".join(str(sum(can_frame_bits(len(d)) for _, d in c)) for c in can),
        seg_serial_bytes=", ".join(str(len(encode_segment_serial(0, 0, 0, p))) for p in pieces),
        seg_status_frames=f"{segment_status_pages_per_s():g}", seg_status_bytes=str(SERIAL_STATUS_BYTES),
        seg_status_115200=f"{100 * status_serial_load(115_200).load:.1f}",
        rows_115200=f"{100 * serial_load(4, 1000, 115_200).load:.1f}")


def _watchdog_table() -> str:
    """``watchdog_ticks`` at a few rates, from the receiver twin's own rule."""
    return ", ".join(f"{ms_ticks(WATCHDOG_MS, hz * 1000)} at {hz} Hz" for hz in (1000, 500, 250, 100))


def _constants() -> str:
    items = [("OMNI_PROTOCOL_VERSION", PROTOCOL_VERSION, "protocol version, reported in STATUS"),
             ("OMNI_WATCHDOG_MS", WATCHDOG_MS, "no fresh row for this long -> ramp to zero"),
             ("base id B", f"0x{DEFAULT_BASE_ID:03X}", "default; configurable, ids B..B+7 (B <= 0x7F8)"),
             ("scale", f"{DEFAULT_SCALE_RADPS_PER_LSB} rad/s per LSB", "default setpoint resolution"),
             ("OMNI_MAX_WHEELS", MAX_WHEELS, "wheels per robot (two setpoint frames on CAN)"),
             ("serial baud", DEFAULT_SERIAL_BAUD, "default, 8N1"),
             ("OMNI_SERIAL_MAX_ENCODED", SERIAL_MAX_ENCODED, "longest COBS frame, 0x00 not counted"),
             ("OMNI_SERIAL_MAX_FRAME", SERIAL_MAX_FRAME, "longest frame on the wire: 0x00, COBS bytes, 0x00"),
             ("OMNI_START_ROWS", START_ROWS, "a live stream arms only on a row with seq below this"),
             ("OMNI_SEQ_WINDOW", SEQ_WINDOW, "a live row plays only if 1 <= seq - last applied <= this"),
             ("OMNI_END_WAIT_MS", END_WAIT_MS, "after a ring's table ended: another session's CONFIG is BUSY "
              "this long, or until the session's STOP")]
    return "\n".join(f"| {n} | {v} | {m} |" for n, v, m in items)


def doc_text() -> str:
    """The complete PROTOCOL.md text."""
    template = resources.files(__package__).joinpath("templates/PROTOCOL.md.in").read_text("utf-8")
    scale = DEFAULT_SCALE_RADPS_PER_LSB
    values = dict(
        version=PROTOCOL_VERSION, notice=NOTICE, constants=_constants(), scale=scale,
        range=f"{INT16_MIN * scale:g} .. {INT16_MAX * scale:g} rad/s", base_id=f"{DEFAULT_BASE_ID:03X}",
        can_summary=_can_summary(), can_frames=_can_frames(), enum_tables=_enum_tables(),
        ex_seq=EXAMPLE_SEQ, ex_wheels_radps=list(EXAMPLE_WHEELS_RADPS), ex_wheels_lsb=_example_lsb(),
        can_example=_can_example(), watchdog_ms=WATCHDOG_MS, watchdog_table=_watchdog_table(),
        status_ms=STATUS_PERIOD_MS, counters_every=COUNTERS_EVERY, heartbeat_ms=STATUS_PERIOD_MS * COUNTERS_EVERY,
        status_frames=f"{status_pages_per_s():g}", buffer_rows=BUFFER_ROWS, refill_rows=REFILL_ROWS_PER_TICK,
        start_rows=START_ROWS, seq_window=SEQ_WINDOW, burst_rows=REFILL_BURST_ROWS,
        burst_frames=2 * REFILL_BURST_ROWS,
        ring_kib=f"{RING_SLOT_BYTES * BUFFER_ROWS / 1024:g}",
        crc_table=_crc_table(), crc_code=_crc_code(), baud=DEFAULT_SERIAL_BAUD,
        serial_summary=_serial_summary(), serial_frames=_serial_frames(), max_decoded=SERIAL_MAX_DECODED,
        max_encoded=SERIAL_MAX_ENCODED, serial_example=_serial_example(), busload_table=_busload_table(),
        busload_report=busload_report(4, 1000, DEFAULT_CAN_BITRATE, DEFAULT_SERIAL_BAUD),
        **_segment_figures())
    return string.Template(template).substitute(values)

