"""C header of the native protocol (``c/omni_protocol.h``), generated from ``definition``.

Constants, message structs and pack/unpack functions are written from the
definition; the hand-written C runtime (CRCs, COBS, CAN latch, serial stream
decoder) comes from ``templates/omni_runtime.h.in`` and uses only generated names.
"""

from __future__ import annotations

import enum
from importlib import resources

from .definition import (CAN_MESSAGES, CRC8, CRC16, DEFAULT_BASE_ID, DEFAULT_SCALE_RADPS_PER_LSB,
                         DEFAULT_SERIAL_BAUD, MAX_WHEELS, PROTOCOL_VERSION, RESERVED_ID_SPAN,
                         SERIAL_CRC_SIZE, SERIAL_MAX_DECODED, SERIAL_MAX_ENCODED, SERIAL_MAX_FRAME,
                         SERIAL_MESSAGES, START_ROWS, SEQ_WINDOW, END_WAIT_MS, SEGMENT_FRAGMENT_BYTES, SEGMENT_MAX_COEFFS,
                         SEGMENT_RING_PIECES,
                         MEANINGS, WATCHDOG_MS, WHEELS_PER_CAN_FRAME, BUFFER_ROWS, STATUS_PERIOD_MS,
                         COUNTERS_EVERY, CanMessage, ConfigResult, ControlOp, ErrorFlag, Field, Flag,
                         Mode, ReceiverState, SerialMessage, StatusFlag, StatusKind, StopReason, Variant)

ENUM_PREFIXES: tuple[tuple[type[enum.IntEnum] | type[enum.IntFlag], str], ...] = (
    (Flag, "OMNI_FLAG_"), (StopReason, "OMNI_STOP_"), (StatusFlag, "OMNI_STATUS_"),
    (ErrorFlag, "OMNI_ERROR_"), (ReceiverState, "OMNI_STATE_"), (Mode, "OMNI_MODE_"),
    (ControlOp, "OMNI_OP_"), (StatusKind, "OMNI_KIND_"), (ConfigResult, "OMNI_CONFIG_"))
CODE_ENUMS: tuple[type[enum.IntEnum], ...] = (StopReason, ReceiverState, ControlOp, StatusKind)
SERIAL_RESULTS = ("OK", "ERR_COBS", "ERR_TRUNCATED", "ERR_OVERSIZE", "ERR_CRC", "ERR_UNKNOWN_TYPE")

_PREAMBLE = """\
/* omni_protocol.h -- omnistream native wire protocol v{version}: host <-> motor-controller firmware.
 *
 * GENERATED FILE -- DO NOT EDIT.  Regenerate with:  python -m firmware_protocol generate
 * Source: firmware_protocol/definition.py and firmware_protocol/templates/omni_runtime.h.in.
 * Documentation: firmware_protocol/PROTOCOL.md.
 *
 * C99, header-only (static inline), no allocation, no dependencies beyond <stddef.h>,
 * <stdint.h> and <string.h> (memcpy of a float).  Every multi-byte field is little-endian.
 */
#ifndef OMNI_PROTOCOL_H
#define OMNI_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#ifdef __cplusplus
extern "C" {{
#endif
"""

_LE_HELPERS = """\
/* ---- Little-endian field access ------------------------------------------ */

static inline uint8_t omni_get_u8(const uint8_t *p) { return p[0]; }
static inline uint16_t omni_get_u16(const uint8_t *p)
{
    return (uint16_t)((uint16_t)p[0] | (uint16_t)((uint16_t)p[1] << 8));
}
static inline int16_t omni_get_i16(const uint8_t *p)
{
    uint16_t v = omni_get_u16(p);
    return (v & 0x8000u) ? (int16_t)(-(int32_t)(0x10000uL - v)) : (int16_t)v;
}
static inline void omni_put_u8(uint8_t *p, uint8_t v) { p[0] = v; }
static inline void omni_put_u16(uint8_t *p, uint16_t v)
{
    p[0] = (uint8_t)(v & 0xFFu);
    p[1] = (uint8_t)(v >> 8);
}
static inline void omni_put_i16(uint8_t *p, int16_t v) { omni_put_u16(p, (uint16_t)v); }
static inline uint32_t omni_get_u32(const uint8_t *p)
{
    return (uint32_t)omni_get_u16(p) | ((uint32_t)omni_get_u16(p + 2) << 16);
}
static inline void omni_put_u32(uint8_t *p, uint32_t v)
{
    omni_put_u16(p, (uint16_t)(v & 0xFFFFu));
    omni_put_u16(p + 2, (uint16_t)(v >> 16));
}
static inline int32_t omni_get_i32(const uint8_t *p)
{
    uint32_t v = omni_get_u32(p);
    return (v & 0x80000000u) ? (int32_t)(-(int32_t)(~v) - 1) : (int32_t)v;
}
static inline void omni_put_i32(uint8_t *p, int32_t v) { omni_put_u32(p, (uint32_t)v); }
/* IEEE-754 binary32, sent as its bit pattern (u32 LE). */
static inline uint32_t omni_f32_bits(float v)
{
    uint32_t bits;
    memcpy(&bits, &v, sizeof bits);
    return bits;
}
static inline float omni_get_f32(const uint8_t *p)
{
    uint32_t bits = omni_get_u32(p);
    float v;
    memcpy(&v, &bits, sizeof v);
    return v;
}
static inline void omni_put_f32(uint8_t *p, float v) { omni_put_u32(p, omni_f32_bits(v)); }
"""

_POSTAMBLE = """\
#ifdef __cplusplus
}
#endif

#endif /* OMNI_PROTOCOL_H */
"""


def _define(name: str, value: str, comment: str = "") -> str:
    line = f"#define {name} {value}"
    return f"{line:<56} /* {comment} */" if comment else line


def _constants() -> list[str]:
    return ["/* ---- Constants ----------------------------------------------------------- */", "",
            _define("OMNI_PROTOCOL_VERSION", str(PROTOCOL_VERSION)),
            _define("OMNI_WATCHDOG_MS", str(WATCHDOG_MS), "no fresh row for this long -> ramp to zero"),
            _define("OMNI_DEFAULT_BASE_ID", f"0x{DEFAULT_BASE_ID:03X}u", "11-bit CAN base id B"),
            _define("OMNI_DEFAULT_SCALE_RADPS_PER_LSB", f"{DEFAULT_SCALE_RADPS_PER_LSB!r}f",
                    "rad/s per setpoint LSB"),
            _define("OMNI_DEFAULT_SERIAL_BAUD", f"{DEFAULT_SERIAL_BAUD}uL"),
            _define("OMNI_MAX_WHEELS", f"{MAX_WHEELS}u"),
            _define("OMNI_SEGMENT_MAX_COEFFS", f"{SEGMENT_MAX_COEFFS}u", "C0..C3: a piece of degree <= 3"),
            _define("OMNI_SEGMENT_RING_MAX", f"{SEGMENT_RING_PIECES}u",
                    "largest OMNI_RX_SEGMENTS: half the piece number's 5 bits"),
            _define("OMNI_SEGMENT_FRAGMENT_BYTES", f"{SEGMENT_FRAGMENT_BYTES}u", "coefficient bytes per SEGMENT_DATA"),
            _define("OMNI_WHEELS_PER_CAN_FRAME", f"{WHEELS_PER_CAN_FRAME}u"),
            _define("OMNI_CAN_ID_BLOCK", f"{RESERVED_ID_SPAN}u", "ids B .. B+7 belong to the protocol"),
            "#ifndef OMNI_BUFFER_ROWS",
            _define("OMNI_BUFFER_ROWS", f"{BUFFER_ROWS}u", "buffered ring; override with -D, a power of two"),
            "#endif",
            _define("OMNI_STATUS_PERIOD_MS", f"{STATUS_PERIOD_MS}u", "STATUS at least this often unless DISARMED"),
            _define("OMNI_COUNTERS_EVERY", f"{COUNTERS_EVERY}u", "a COUNTERS page every Nth STATUS period"),
            _define("OMNI_START_ROWS", f"{START_ROWS}u", "a live stream arms only on a row with seq below"),
            _define("OMNI_SEQ_WINDOW", f"{SEQ_WINDOW}u", "a live row is ahead if 1 <= seq - last <= this"),
            _define("OMNI_END_WAIT_MS", f"{END_WAIT_MS}u", "after a table's end: BUSY to another session this long"),
            _define("OMNI_CRC8_POLY", f"0x{CRC8.poly:02X}u"), _define("OMNI_CRC8_INIT", f"0x{CRC8.init:02X}u"),
            _define("OMNI_CRC16_POLY", f"0x{CRC16.poly:04X}u"),
            _define("OMNI_CRC16_INIT", f"0x{CRC16.init:04X}u"), ""]


def _enums() -> list[str]:
    lines = ["/* ---- Flags and codes -------------------------------------------------------- */", ""]
    for enum_type, prefix in ENUM_PREFIXES:
        lines.append(f"/* {enum_type.__name__}: {(enum_type.__doc__ or '').strip()} */")
        width = 0 if enum_type in CODE_ENUMS else 2
        lines += [_define(prefix + str(m.name), f"0x{int(m):02X}u" if width else f"{int(m)}u",
                          MEANINGS[enum_type][str(m.name)]) for m in enum_type]
        lines.append("")
    return lines


def _c_name(message: CanMessage | SerialMessage) -> str:
    return message.name.lower()


def _struct_lines(fields: tuple[Field, ...], type_name: str, doc: str, seq: bool = False,
                  array: Field | None = None) -> list[str]:
    lines = [f"/* {doc} */", "typedef struct {"]
    if seq:
        lines.append("    uint16_t seq;")
    for f in fields:
        decl = f"    {f.wire.c_type} {f.name}" + (f"[{f.count}]" if f.count > 1 else "") + ";"
        lines.append(f"{decl:<40} /* {f.doc} */")
    if array is not None:
        lines.append(f"    {array.wire.c_type} {array.name}[{_cap(array)}];   /* {array.doc}; n used */")
    return lines + [f"}} {type_name};", ""]


def _cap(array: Field) -> str:
    """The C constant bounding an array's count n."""
    return "OMNI_MAX_WHEELS" if array.count == MAX_WHEELS and array.scaled else "OMNI_SEGMENT_MAX_COEFFS"


def _field_access(fields: tuple[Field, ...], start: int, pack: bool) -> list[str]:
    lines, at = [], start
    for f in fields:
        for i in range(f.count):
            member = f"m->{f.name}" + (f"[{i}]" if f.count > 1 else "")
            if pack:
                lines.append(f"    omni_put_{f.wire.name}(&data[{at}], {member});")
            else:
                lines.append(f"    {member} = omni_get_{f.wire.name}(&data[{at}]);")
            at += f.wire.size
    return lines


def _variant(message: str, v: Variant) -> list[str]:
    """Struct, pack and unpack of one CONTROL opcode / STATUS page (the same bytes on both links)."""
    name, upper = f"{message.lower()}_{v.name.lower()}", f"{message}_{v.name}"
    t = f"omni_{name}_t"
    selector = "OMNI_OP_" if message == "CONTROL" else "OMNI_KIND_"
    lines = [_define(f"OMNI_LEN_{upper}", f"{v.size}u", f"bytes of {message} {v.name}, byte 0 included"), ""]
    if v.fields:
        lines += _struct_lines(v.fields, t, f"{message} {v.name} ({selector}{v.name}, {v.size} bytes): {v.doc}")
    else:
        lines += [f"/* {message} {v.name} ({selector}{v.name}, {v.size} byte): {v.doc} No fields. */", ""]
    arg = f", const {t} *m" if v.fields else ""
    lines += [f"/* Writes OMNI_LEN_{upper} bytes (a CAN payload, or the payload of a serial frame). */",
              f"static inline uint8_t omni_pack_{name}(uint8_t data[OMNI_LEN_{upper}]{arg})", "{",
              f"    data[0] = {selector}{v.name};", *_field_access(v.fields, 1, True),
              f"    return OMNI_LEN_{upper};", "}", ""]
    if v.fields:
        lines += [f"/* Returns 0, or -1 if len is not OMNI_LEN_{upper} or byte 0 is not {selector}{v.name}. */",
                  f"static inline int omni_unpack_{name}(const uint8_t *data, uint8_t len, {t} *m)", "{",
                  f"    if (len != OMNI_LEN_{upper} || data[0] != {selector}{v.name}) {{",
                  "        return -1;", "    }", *_field_access(v.fields, 1, False), "    return 0;", "}", ""]
    return lines


def _can_message(m: CanMessage) -> list[str]:
    name, upper = _c_name(m), m.name
    if m.variants:
        direction = "host -> firmware" if m.sender == "HOST" else "firmware -> host"
        lines = [_define(f"OMNI_CAN_OFFSET_{upper}", f"{m.id_offset}u", f"{m.name}, {direction}"),
                 _define(f"OMNI_CAN_DLC_{upper}", f"{m.dlc}u", "the longest; each variant has its own length"),
                 _define(f"OMNI_CAN_ID_{upper}(base)", f"((uint32_t)(base) + OMNI_CAN_OFFSET_{upper})"), ""]
        for v in m.variants:
            lines += _variant(m.name, v)
        return lines
    direction = "host -> firmware" if m.sender == "HOST" else "firmware -> host"
    t = f"omni_can_{name}_t"
    lines = [_define(f"OMNI_CAN_OFFSET_{upper}", f"{m.id_offset}u", f"{m.name}, {direction}"),
             _define(f"OMNI_CAN_DLC_{upper}", f"{m.dlc}u"),
             _define(f"OMNI_CAN_ID_{upper}(base)", f"((uint32_t)(base) + OMNI_CAN_OFFSET_{upper})"), ""]
    lines += _struct_lines(m.fields, t, f"{m.name} (id B+{m.id_offset}, DLC {m.dlc}): {m.doc}")
    lines += [f"static inline void omni_can_pack_{name}(uint8_t data[OMNI_CAN_DLC_{upper}], const {t} *m)",
              "{", *_field_access(m.fields, 0, True), "}", "",
              f"/* Returns 0, or -1 if dlc is not OMNI_CAN_DLC_{upper}. */",
              f"static inline int omni_can_unpack_{name}(const uint8_t *data, uint8_t dlc, {t} *m)",
              "{", f"    if (dlc != OMNI_CAN_DLC_{upper}) {{", "        return -1;", "    }",
              *_field_access(m.fields, 0, False), "    return 0;", "}", ""]
    return lines


def _serial_defines(m: SerialMessage) -> list[str]:
    upper = m.name
    direction = "host -> firmware" if m.sender == "HOST" else "firmware -> host"
    size = (f"({m.fixed_size}u + {m.array.wire.size}u * (size_t)(n) + {SERIAL_CRC_SIZE}u)" if m.array
            else f"{m.size(0)}u")
    lines = [_define(f"OMNI_SERIAL_TYPE_{upper}", f"0x{m.type_code:02X}u", f"{m.name}, {direction}"),
             _define(f"OMNI_SERIAL_FIXED_{upper}", f"{m.fixed_size}u", "type, seq and fixed fields")]
    if m.variants:
        return lines + [_define(f"OMNI_SERIAL_SIZE_{upper}(len)", f"({m.fixed_size}u + (size_t)(len) + "
                                f"{SERIAL_CRC_SIZE}u)", "decoded, CRC included, len payload bytes"), ""]
    return lines + [_define(f"OMNI_SERIAL_SIZE_{upper}" + ("(n)" if m.array else ""), size,
                            "decoded, CRC included"), ""]


_MUX_STRUCT = [
    "/* Serial CONTROL / STATUS: seq, then the payload of one CONTROL opcode or STATUS page",
    " * (unpack it with omni_unpack_control_* / omni_unpack_status_*). */",
    "typedef struct {", "    uint16_t seq;", "    uint8_t len;                        /* payload bytes, 1..8 */",
    "    uint8_t data[8];                    /* data[0]: opcode or kind */", "} omni_serial_mux_t;", ""]


def _serial_mux(m: SerialMessage) -> list[str]:
    name, upper = _c_name(m), m.name
    return [
        f"/* Frame a serial {m.name} (type 0x{m.type_code:02X}) of seq and a 1..8 byte payload made by",
        f" * omni_pack_{name}_*: 0x00, the COBS bytes, 0x00.  Returns the byte count. */",
        f"static inline size_t omni_serial_pack_{name}(uint8_t out[OMNI_SERIAL_MAX_FRAME], uint16_t seq,",
        "                                            const uint8_t *payload, uint8_t len)", "{",
        "    uint8_t data[OMNI_SERIAL_MAX_DECODED];", "    size_t n, i;",
        f"    data[0] = OMNI_SERIAL_TYPE_{upper};", "    omni_put_u16(&data[1], seq);",
        "    n = (len > 8u) ? 8u : len;", "    for (i = 0u; i < n; ++i) {", "        data[3u + i] = payload[i];",
        "    }", "    n += 3u;", "    omni_put_u16(&data[n], omni_crc16_update(OMNI_CRC16_INIT, data, n));",
        "    out[0] = 0u;", "    n = omni_cobs_encode(data, n + 2u, out + 1);", "    out[n + 1u] = 0u;",
        "    return n + 2u;", "}", "",
        f"static inline void omni_serial_unpack_{name}(const uint8_t *data, size_t len, omni_serial_mux_t *m)",
        "{", "    size_t i;", "    m->seq = omni_get_u16(&data[1]);", "    m->len = (uint8_t)(len - 5u);",
        "    for (i = 0u; i < 8u; ++i) {", "        m->data[i] = (i < m->len) ? data[3u + i] : 0u;", "    }", "}", ""]


def _mux_length_cases(m: SerialMessage) -> list[str]:
    """The length rule of a multiplexed serial frame: the variant's size, any size up to the longest otherwise."""
    lines = ["        if (len < OMNI_SERIAL_FIXED_%s + 1u + 2u) {" % m.name,
             "            return OMNI_SERIAL_ERR_TRUNCATED;", "        }",
             "        switch (frame[OMNI_SERIAL_FIXED_%s]) {" % m.name]
    prefix = "OMNI_OP_" if m.name == "CONTROL" else "OMNI_KIND_"
    for v in m.variants:
        lines += [f"        case {prefix}{v.name}:",
                  f"            expected = OMNI_SERIAL_FIXED_{m.name} + OMNI_LEN_{m.name}_{v.name} + 2u;",
                  "            break;"]
    lines += ["        default: /* unknown: checked after the CRC, as the type */",
              f"            if (len > {m.max_size}u) {{", "                return OMNI_SERIAL_ERR_OVERSIZE;",
              "            }", "            expected = len;", "            break;", "        }"]
    return lines


def _serial_message(m: SerialMessage) -> list[str]:
    name, upper = _c_name(m), m.name
    if m.variants:
        return _serial_mux(m)
    t = f"omni_serial_{name}_t"
    lines = _struct_lines(m.fields, t, f"serial {m.name} (type 0x{m.type_code:02X}): {m.doc}", seq=True,
                          array=m.array)
    pack = ["    uint8_t data[OMNI_SERIAL_MAX_DECODED];", "    size_t len;",
            f"    data[0] = OMNI_SERIAL_TYPE_{upper};", "    omni_put_u16(&data[1], m->seq);",
            *_field_access(m.fields, 3, True)]
    unpack = ["    m->seq = omni_get_u16(&data[1]);", *_field_access(m.fields, 3, False)]
    if m.array:
        cap, w, size = _cap(m.array), m.array.wire.name, m.array.wire.size
        pack += [f"    data[OMNI_SERIAL_FIXED_{upper} - 1u] = (m->n > {cap}) ? (uint8_t){cap} : m->n;",
                 f"    for (len = 0u; len < data[OMNI_SERIAL_FIXED_{upper} - 1u]; ++len) {{",
                 f"        omni_put_{w}(&data[OMNI_SERIAL_FIXED_{upper} + {size}u * len], m->{m.array.name}[len]);",
                 "    }", f"    len = OMNI_SERIAL_FIXED_{upper} + {size}u * len;"]
        unpack += [f"    for (i = 0u; i < {cap}; ++i) {{",
                   f"        m->{m.array.name}[i] = (i < m->n) ? omni_get_{w}(&data[OMNI_SERIAL_FIXED_{upper} + {size}u * i]) : 0;",
                   "    }"]
        unpack.insert(0, "    size_t i;")
    else:
        pack.append(f"    len = OMNI_SERIAL_FIXED_{upper};")
    pack += ["    omni_put_u16(&data[len], omni_crc16_update(OMNI_CRC16_INIT, data, len));",
             "    out[0] = 0u;", "    len = omni_cobs_encode(data, len + 2u, out + 1);", "    out[len + 1u] = 0u;",
             "    return len + 2u;"]
    return lines + [
        "/* Frame m into out: 0x00, the COBS bytes, 0x00; returns the byte count. */",
        f"static inline size_t omni_serial_pack_{name}(uint8_t out[OMNI_SERIAL_MAX_FRAME], const {t} *m)",
        "{", *pack, "}", "",
        "/* data: a decoded frame whose length omni_serial_parse has checked. */",
        f"static inline void omni_serial_unpack_{name}(const uint8_t *data, {t} *m)",
        "{", *unpack, "}", ""]


def _serial_parse() -> list[str]:
    lines = ["typedef struct {", "    uint8_t type; /* OMNI_SERIAL_TYPE_* */", "    union {"]
    lines += [f"        omni_serial_{'mux' if m.variants else _c_name(m)}_t {_c_name(m)};" for m in SERIAL_MESSAGES]
    lines += ["    } u;", "} omni_serial_msg_t;", "",
              "/* Check a decoded frame (length, then CRC-16, then type) and unpack it into *msg.",
              " * Returns OMNI_SERIAL_OK or the OMNI_SERIAL_ERR_* kind. */",
              "static inline int omni_serial_parse(const uint8_t *frame, size_t len, omni_serial_msg_t *msg)",
              "{", "    size_t expected = 0u;", "    int known = 1;",
              "    if (len < 5u) {", "        return OMNI_SERIAL_ERR_TRUNCATED;", "    }",
              "    switch (frame[0]) {"]
    for m in SERIAL_MESSAGES:
        upper = m.name
        lines.append(f"    case OMNI_SERIAL_TYPE_{upper}:")
        if m.variants:
            lines += _mux_length_cases(m)
        elif m.array:
            count = f"frame[OMNI_SERIAL_FIXED_{upper} - 1u]"
            lines += [f"        if (len < OMNI_SERIAL_SIZE_{upper}(0u)) {{",
                      "            return OMNI_SERIAL_ERR_TRUNCATED;", "        }",
                      f"        if ({count} > {_cap(m.array)}) {{", "            return OMNI_SERIAL_ERR_OVERSIZE;",
                      "        }", f"        expected = OMNI_SERIAL_SIZE_{upper}({count});"]
        else:
            lines.append(f"        expected = OMNI_SERIAL_SIZE_{upper};")
        lines.append("        break;")
    lines += ["    default:", "        known = 0;", "        break;", "    }",
              "    if (known && len != expected) {",
              "        return (len < expected) ? OMNI_SERIAL_ERR_TRUNCATED : OMNI_SERIAL_ERR_OVERSIZE;", "    }",
              "    if (omni_crc16_update(OMNI_CRC16_INIT, frame, len - 2u) != omni_get_u16(&frame[len - 2u])) {",
              "        return OMNI_SERIAL_ERR_CRC;", "    }", "    msg->type = frame[0];", "    switch (frame[0]) {"]
    for m in SERIAL_MESSAGES:
        lines.append(f"    case OMNI_SERIAL_TYPE_{m.name}:")
        if m.variants:
            prefix = "OMNI_OP_" if m.name == "CONTROL" else "OMNI_KIND_"
            known = " ||\n              ".join(f"frame[OMNI_SERIAL_FIXED_{m.name}] == {prefix}{v.name}"
                                            for v in m.variants)
            lines += [f"        if (!({known})) {{", "            return OMNI_SERIAL_ERR_UNKNOWN_TYPE;", "        }",
                      f"        omni_serial_unpack_{_c_name(m)}(frame, len, &msg->u.{_c_name(m)});"]
        else:
            lines.append(f"        omni_serial_unpack_{_c_name(m)}(frame, &msg->u.{_c_name(m)});")
        lines.append("        return OMNI_SERIAL_OK;")
    return lines + ["    default:", "        return OMNI_SERIAL_ERR_UNKNOWN_TYPE;", "    }", "}", ""]


def _serial_constants() -> list[str]:
    lines = ["/* ---- Serial frames: 0x00, COBS(type u8, seq u16, payload, CRC-16 u16), 0x00 ---- */", ""]
    for m in SERIAL_MESSAGES:
        lines += _serial_defines(m)
    lines += [_define("OMNI_SERIAL_MAX_DECODED", f"{SERIAL_MAX_DECODED}u", "largest decoded frame"),
              _define("OMNI_SERIAL_MAX_ENCODED", f"{SERIAL_MAX_ENCODED}u", "largest COBS frame, 0x00 excluded"),
              _define("OMNI_SERIAL_MAX_FRAME", f"{SERIAL_MAX_FRAME}u", "largest frame sent: 0x00, COBS, 0x00")]
    lines += [_define(f"OMNI_SERIAL_{r}", str(i)) for i, r in enumerate(SERIAL_RESULTS)]
    return lines + [""]


def header_text() -> str:
    """The complete ``omni_protocol.h`` text."""
    runtime = resources.files(__package__).joinpath("templates/omni_runtime.h.in").read_text("utf-8")
    before, after = runtime.split("/* @@MESSAGES@@ */\n")
    can = ["/* ---- CAN messages: classic frames, 11-bit id = B + offset ------------------ */", ""]
    for m in CAN_MESSAGES:
        can += _can_message(m)
    serial = list(_MUX_STRUCT)
    for s in SERIAL_MESSAGES:
        serial += _serial_message(s)
    generated = "\n".join(_constants() + _enums() + _serial_constants()) + "\n" + _LE_HELPERS + "\n"
    messages = "\n".join(can + serial + _serial_parse())
    return (_PREAMBLE.format(version=PROTOCOL_VERSION) + "\n" + generated + before + messages + "\n"
            + after + "\n" + _POSTAMBLE)
