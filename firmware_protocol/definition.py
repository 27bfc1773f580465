"""The one definition of the native wire protocol (v3: live ticks, buffered playback, sessions;
firmware_protocol/PROTOCOL.md).

Every message, field, identifier offset, flag and reason code is declared here
once (the codes in ``codes``, re-exported here).  The Python codec builds its ``struct.Struct`` objects from these
declarations, and the DBC file, the C header and PROTOCOL.md are generated from
them (``python -m firmware_protocol generate``), so none of them can drift.
"""

from __future__ import annotations

from dataclasses import dataclass

# The codes are part of the one definition; they live in codes.py and are re-exported here.
from .codes import (FLAG_ENUMS, MEANINGS, REASON_ENUMS, ConfigResult, ControlOp, ErrorFlag,  # noqa: F401
                    Flag, Mode, ReceiverState, StatusFlag, StatusKind, StopReason)

PROTOCOL_VERSION = 3
DEFAULT_BASE_ID = 0x100
DEFAULT_SCALE_RADPS_PER_LSB = 0.01
WATCHDOG_MS = 20
MAX_WHEELS = 8
WHEELS_PER_CAN_FRAME = 4
MAX_STANDARD_ID = 0x7FF
DEFAULT_SERIAL_BAUD = 1_000_000
DEFAULT_CAN_BITRATE = 1_000_000  # the CAN bus assumed when none is named (busload, dry run)
BUFFER_ROWS = 256  # default ring of the buffered mode (a power of two; the C takes -DOMNI_BUFFER_ROWS=N)
STATUS_PERIOD_MS = 10  # STATUS pages at least this often while not DISARMED
DEFAULT_FEEDBACK_HZ = 100.0  # FEEDBACK a second from the emulator and the simulated base (motor.py)
COUNTERS_EVERY = 10  # a COUNTERS page every 10th STATUS period (and the heartbeat while DISARMED)
REFILL_ROWS_PER_TICK = 2  # the host queues at most this many rows per tick period (bus budget)
REFILL_BURST_ROWS = 2 * REFILL_ROWS_PER_TICK  # most rows one late host wake-up sends back to back
START_ROWS = 8  # a live stream arms only on a row with seq < START_ROWS: its first rows
SEQ_WINDOW = 1024  # a live row is ahead of the last applied one if 1 <= seq - last <= SEQ_WINDOW (mod 65536)
END_WAIT_MS = 2000  # after a buffered table's end, another session's CONFIG is BUSY this long (or until the STOP)
INT16_MIN, INT16_MAX = -32768, 32767  # the range of a wheel setpoint (int16 LSB)
# Segments mode (firmware built with -DOMNI_RX_SEGMENTS=N: a ring of N pieces per wheel)
SEGMENT_RING_PIECES = 16  # the largest ring (and the recommended one): half the 5-bit piece number
SEGMENT_NUMBER_MOD = 32  # a piece's number travels mod 32 (tag bits 3..7)
SEGMENT_FRAGMENT_BYTES = 6  # coefficient bytes per CAN SEGMENT_DATA frame
SEGMENT_MAX_COEFFS = 4  # C0..C3 of a cubic

HOST = "HOST"
FIRMWARE = "FIRMWARE"


@dataclass(frozen=True)
class WireType:
    """A little-endian integer type on the wire."""

    name: str
    struct_code: str
    size: int
    signed: bool
    c_type: str
    is_float: bool = False

    @property
    def min_value(self) -> float:
        if self.is_float:
            return -F32_MAX
        return -(1 << (8 * self.size - 1)) if self.signed else 0

    @property
    def max_value(self) -> float:
        if self.is_float:
            return F32_MAX
        return (1 << (8 * self.size - (1 if self.signed else 0))) - 1


F32_MAX = 3.4028234663852886e38
U8 = WireType("u8", "B", 1, False, "uint8_t")
U16 = WireType("u16", "H", 2, False, "uint16_t")
I16 = WireType("i16", "h", 2, True, "int16_t")
U32 = WireType("u32", "I", 4, False, "uint32_t")
I32 = WireType("i32", "i", 4, True, "int32_t")
F32 = WireType("f32", "f", 4, True, "float", is_float=True)


@dataclass(frozen=True)
class Field:
    """One field of a message; ``count > 1`` is an array of consecutive elements.

    ``index_base`` numbers the elements (wheels 4..7 of SETPOINT_4_7), ``scaled``
    marks wheel speeds whose physical value is raw * scale in ``unit``.
    """

    name: str
    wire: WireType
    doc: str
    count: int = 1
    index_base: int = 0
    scaled: bool = False
    unit: str = ""
    enum_name: str = ""

    @property
    def size(self) -> int:
        return self.wire.size * self.count

    def element_names(self) -> tuple[str, ...]:
        """Signal names of the elements (``wheel4`` .. ``wheel7``), or the field name."""
        if self.count == 1:
            return (self.name,)
        return tuple(f"{self.name}{self.index_base + i}" for i in range(self.count))


@dataclass(frozen=True)
class Variant:
    """One layout of a multiplexed message: byte 0 (the selector) = ``code``, then ``fields``."""

    name: str
    code: int
    fields: tuple[Field, ...]
    doc: str

    @property
    def size(self) -> int:
        """Bytes of the variant, the selector byte included."""
        return 1 + sum(f.size for f in self.fields)

    @property
    def struct_format(self) -> str:
        return "<B" + "".join(f.wire.struct_code * f.count for f in self.fields)


@dataclass(frozen=True)
class CanMessage:
    """A classic CAN frame with an 11-bit id ``base_id + id_offset``.

    A multiplexed message (``variants``) has no fixed ``fields``: byte 0 is the
    ``selector`` (an enum named by ``selector_enum``) and picks the variant, whose
    length is its DLC (``dlc`` is then the largest).
    """

    name: str
    id_offset: int
    dlc: int
    sender: str
    fields: tuple[Field, ...]
    doc: str
    variants: tuple[Variant, ...] = ()
    selector: str = ""
    selector_enum: str = ""

    def __post_init__(self) -> None:
        if self.variants:
            if self.fields or max(v.size for v in self.variants) != self.dlc:
                raise ValueError(f"{self.name}: variants must fill DLC {self.dlc} at most")
        elif sum(f.size for f in self.fields) != self.dlc:
            raise ValueError(f"{self.name}: fields do not fill DLC {self.dlc}")

    @property
    def struct_format(self) -> str:
        return "<" + "".join(f.wire.struct_code * f.count for f in self.fields)

    @property
    def fixed_dlc(self) -> bool:
        """Whether every frame of this message has DLC ``dlc``."""
        return all(v.size == self.dlc for v in self.variants)


@dataclass(frozen=True)
class SerialMessage:
    """A serial frame: u8 type, u16 seq, the fixed fields, then an optional array.

    ``array`` (if any) has n elements (at most ``array.count``), where n is the last fixed field.
    With ``variants`` the payload is one variant (selector byte + its fields), the same
    bytes as the CAN message of that name.
    """

    name: str
    type_code: int
    sender: str
    seq_doc: str
    fields: tuple[Field, ...]
    array: Field | None
    doc: str
    variants: tuple[Variant, ...] = ()
    selector: str = ""
    selector_enum: str = ""

    @property
    def fixed_format(self) -> str:
        return "<BH" + "".join(f.wire.struct_code * f.count for f in self.fields)

    @property
    def fixed_size(self) -> int:
        return 3 + sum(f.size for f in self.fields)

    def size(self, n: int = 0) -> int:
        """Decoded frame size in bytes, CRC included, for an array of ``n`` elements."""
        return self.fixed_size + (self.array.wire.size * n if self.array else 0) + SERIAL_CRC_SIZE

    def variant_size(self, variant: Variant) -> int:
        """Decoded frame size of one variant, CRC included."""
        return self.fixed_size + variant.size + SERIAL_CRC_SIZE

    @property
    def max_size(self) -> int:
        if self.variants:
            return max(self.variant_size(v) for v in self.variants)
        return self.size(self.array.count if self.array else 0)


def _wheels(first: int, what: str) -> Field:
    return Field("wheel", I16, f"{what} of the wheel (LSB = scale, rad/s)", count=4,
                 index_base=first, scaled=True, unit="rad/s")


_SEQ_DOC = ("tick counter mod 65536: the table row index while the table plays, "
            "continuing +1 per tick through the safe-stop ramp")
_FLAGS = Field("flags", U8, "bit0 ENABLE, bit1 LAST (final table row), bit2 STOP "
               "(safe-stop ramp tick), bit3 QUEUE (buffered row); other bits 0", enum_name="Flag")
_REASON = Field("reason", U8, "0 end of table, 1 operator abort, 2 fault, 3 emergency",
                enum_name="StopReason")
_TOKEN = Field("token", U8, "any value, the same in CONFIG_A and CONFIG_B of one handshake")
_RATE = Field("rate_mhz", U32, "tick rate in mHz (1 kHz = 1000000)")
_SCALE = Field("scale", F32, "rad/s per setpoint LSB (IEEE-754 binary32)", unit="rad/s")
_ACCEL = Field("accel_step", U16, "largest output change per tick, LSB (>= 1)")
_STATE = Field("state", U8, "ReceiverState: 0 DISARMED, 1 ARMED, 2 STOPPING, 3 LATCHED",
               enum_name="ReceiverState")


def _count(name: str, doc: str) -> Field:
    return Field(name, U16, f"{doc}, since boot, mod 65536")
_VERSION = Field("version", U8, "OMNI_PROTOCOL_VERSION of the firmware")
_PIECE_TAG = Field("tag", U8, "bits 0..2 wheel (0..7), bits 3..7 the piece's number mod 32 (its index in "
                              "the wheel's run of pieces, from 0 at CLEAR)")

CONTROL_VARIANTS: tuple[Variant, ...] = (
    Variant("CONFIG_A", ControlOp.CONFIG_A, (
        _TOKEN, Field("wheels", U8, "wheel count 1..8"),
        Field("mode", U8, "Mode: exactly one bit, 1 live, 2 buffered or 4 segments", enum_name="Mode"),
        _RATE),
        "Handshake, first half (host's robot)."),
    Variant("CONFIG_B", ControlOp.CONFIG_B, (_TOKEN, _ACCEL, _SCALE),
            "Handshake, second half: the firmware checks both halves and answers ECHO_A + ECHO_B."),
    Variant("PLAY", ControlOp.PLAY, (), "Buffered: play the ring from the play index, a row per tick."),
    Variant("HOLD", ControlOp.HOLD, (), "Buffered: stop playing and ramp to zero; the queue is kept."),
    Variant("CLEAR", ControlOp.CLEAR, (Field("seq", U16, "seq of the first row to play"),),
            "Buffered: discard the queue, stop playing (ramp to zero), play index = seq."),
    Variant("SESSION", ControlOp.SESSION, (
        _TOKEN, Field("session", U16, "the session id the host drew for this handshake, 1..65535")),
        "Handshake, first frame (protocol 3): then CONFIG_A and CONFIG_B with the same token."),
    Variant("SEGMENT_HEAD", ControlOp.SEGMENT_HEAD, (
        _PIECE_TAG, Field("start", U16, "the piece's first tick, in the row seq space (mod 65536)"),
        Field("head", U32, "the piece's head word: bits 0..14 length, 15..16 degree d, 17..31 shifts")),
        "Segments: the first frame of a piece; SEGMENT_DATA frames with its coefficients follow."),
    Variant("SEGMENT_DATA", ControlOp.SEGMENT_DATA, (
        Field("tag", U8, "bits 0..2 wheel, bits 3..4 fragment 1..3, bits 5..7 piece number mod 8"),
        Field("data", U8, "the next 6 bytes of C0..Cd (int32 LE each, in order); past Cd: 0",
              count=SEGMENT_FRAGMENT_BYTES)),
        "Segments: coefficient bytes of the piece of the SEGMENT_HEAD just before (1 + d) x 4 bytes, "
        "in 1, 2, 2 or 3 frames."),
    Variant("SEGMENT_END", ControlOp.SEGMENT_END, (
        Field("end", U16, "the tick after the last one of the table (mod 65536): playing stops there"),),
        "Segments: where the table ends (the rows' LAST flag); repeat it freely."),
)

STATUS_VARIANTS: tuple[Variant, ...] = (
    Variant("STATE", StatusKind.STATE, (
        _STATE,
        Field("status", U8, "StatusFlag bits", enum_name="StatusFlag"),
        Field("errors", U8, "ErrorFlag bits latched since the previous STATE page", enum_name="ErrorFlag"),
        Field("boot_id", U16, "drawn by the firmware at boot: another value means it restarted"),
        Field("session", U16, "session id of the last accepted CONFIG (0: none since boot)"),
    ), "Receiver state and identity: which boot, which session."),
    Variant("BUFFER", StatusKind.BUFFER, (
        _STATE,
        Field("play", U16, "play index: seq of the next row to play"),
        Field("level", U16, "rows queued ahead of the play index, holes included"),
        _count("holes", "rows not played at their tick (missing or busy; previous row held)"),
    ), "Buffered playback."),
    Variant("ECHO_A", StatusKind.ECHO_A, (
        _VERSION, Field("wheels", U8, "the firmware's wheel count"),
        Field("modes", U8, "Mode bits the firmware supports", enum_name="Mode"),
        Field("rate_mhz", U32, "the firmware's tick rate, mHz")),
        "Handshake answer, first half: the firmware's own configuration."),
    Variant("ECHO_B", StatusKind.ECHO_B, (
        Field("result", U8, "ConfigResult bits; 0 = CONFIG accepted (mode switched, session taken)",
              enum_name="ConfigResult"),
        Field("accel_step", U16, "the firmware's accel step, LSB per tick"),
        Field("scale", F32, "the firmware's scale, rad/s per LSB", unit="rad/s")),
        "Handshake answer, second half."),
    Variant("COUNTERS", StatusKind.COUNTERS, (
        _VERSION,
        _count("seq_gaps", "applied seq not previous + 1"),
        _count("crc_errors", "CAN ticks with a CRC-8 mismatch"),
        _count("missing_setpoint", "SYNC before every setpoint frame of its tick"),
    ), "Version and error counters."),
    Variant("CLOCK", StatusKind.CLOCK, (
        _STATE,
        Field("seq", U16, "buffered mode: the play index (that row plays at tick + 1 while playing); "
                          "live mode: the seq of the last applied row"),
        Field("tick", U32, "firmware ticks since boot, mod 2^32, at the end of which seq held"),
    ), "The firmware's clock: one receive stamp pairs a firmware tick with the play position."),
    Variant("FAULTS", StatusKind.FAULTS, (
        _STATE,
        _count("watchdog_trips", "watchdog expiries"),
        _count("underruns", "ring empty before LAST"),
        _count("rx_errors", "frames and rows rejected (crc, missing, bad_frame, serial, wrong_count, "
                            "rejected_rows, overflow)"),
    ), "Faults."),
    Variant("LINK", StatusKind.LINK, (
        _STATE,
        _count("bad_frames", "extended, remote, wrong-DLC or unknown frames of the block"),
        _count("serial_errors", "serial frames rejected (COBS, length, CRC, type, wheel count)"),
        _count("overwritten", "live rows replaced by a newer one before a firmware tick"),
    ), "Link errors."),
    Variant("ROWS", StatusKind.ROWS, (
        _STATE,
        _count("applied", "rows that set the target at a tick"),
        _count("stale", "live rows ignored for a seq not ahead of the last applied (duplicates included)"),
        _count("slot_busy", "ring slots being rewritten by the receive ISR at their tick (played as holes)"),
    ), "Rows."),
    Variant("PIECES", StatusKind.PIECES, (
        _STATE,
        _count("queued", "segments: pieces stored in a wheel's ring"),
        _count("refused", "segments: pieces refused (mode, wheel, window, shape) or broken (CAN fragments "
                          "lost or out of order)"),
        _count("skipped", "segments: pieces never played (all their ticks had passed, or a later piece was due)"),
    ), "Segments mode: pieces."),
)

CAN_MESSAGES: tuple[CanMessage, ...] = (
    CanMessage("SETPOINT_0_3", 0, 8, HOST, (_wheels(0, "speed setpoint"),),
               "Setpoints of wheels 0..3 for the coming SYNC; unused slots 0."),
    CanMessage("SETPOINT_4_7", 1, 8, HOST, (_wheels(4, "speed setpoint"),),
               "Setpoints of wheels 4..7; sent only when the robot has more than 4 wheels."),
    CanMessage("SYNC", 2, 4, HOST, (
        Field("seq", U16, _SEQ_DOC),
        _FLAGS,
        Field("crc8", U8, "CRC-8 over this tick's setpoint payload bytes then SYNC bytes 0..2"),
    ), "Ends a tick: live, applied at the next firmware tick; with QUEUE, stored in the ring."),
    CanMessage("STOP", 3, 1, HOST, (_REASON,),
               "Ramp to zero now (the buffered queue is discarded); EMERGENCY latches."),
    CanMessage("FEEDBACK_0_3", 4, 8, FIRMWARE, (_wheels(0, "measured speed"),),
               "Measured speeds of wheels 0..3 (controller units); unused slots 0."),
    CanMessage("FEEDBACK_4_7", 5, 8, FIRMWARE, (_wheels(4, "measured speed"),),
               "Measured speeds of wheels 4..7; only with more than 4 wheels."),
    CanMessage("STATUS", 6, 8, FIRMWARE, (), "Firmware state, one page per frame (byte 0 = kind).",
               STATUS_VARIANTS, "kind", "StatusKind"),
    CanMessage("CONTROL", 7, 8, HOST, (), "Handshake and buffered playback control (byte 0 = opcode); "
               "DLC = the opcode's length.", CONTROL_VARIANTS, "opcode", "ControlOp"),
)

SERIAL_CRC_SIZE = 2
SERIAL_MESSAGES: tuple[SerialMessage, ...] = (
    SerialMessage("SETPOINT", 0x01, HOST, _SEQ_DOC, (
        _FLAGS,
        Field("n", U8, "wheel count n (1..8)"),
    ), Field("wheel", I16, "speed setpoint of each wheel (LSB = scale, rad/s)", count=MAX_WHEELS,
             scaled=True, unit="rad/s"),
        "Setpoints of all n wheels: live, applied at the next firmware tick; with QUEUE, stored."),
    SerialMessage("STOP", 0x03, HOST, "the tick counter continued: the last setpoint's seq + 1, + 2, + 3 "
                  "for the three repeats", (_REASON,),
                  None, "Ramp to zero now (the buffered queue is discarded); EMERGENCY latches."),
    SerialMessage("CONTROL", 0x05, HOST, "the host's tick counter when sent (informational)", (),
                  None, "The bytes of a CAN CONTROL frame: opcode, then its fields.",
                  CONTROL_VARIANTS, "opcode", "ControlOp"),
    SerialMessage("SEGMENT", 0x06, HOST, "the piece's first tick, in the row seq space (mod 65536)", (
        _PIECE_TAG,
        Field("head", U32, "the piece's head word: bits 0..14 length, 15..16 degree d, 17..31 shifts"),
        Field("n", U8, "coefficient count n = d + 1 (1..4)"),
    ), Field("coeff", I32, "the coefficients C0 .. C(n-1)", count=SEGMENT_MAX_COEFFS),
        "Segments: one whole piece of one wheel (the CAN SEGMENT_HEAD + SEGMENT_DATA frames in one)."),
    SerialMessage("STATUS", 0x81, FIRMWARE, "seq of the last applied row", (), None,
                  "The bytes of a CAN STATUS frame: kind, then its fields.",
                  STATUS_VARIANTS, "kind", "StatusKind"),
    SerialMessage("FEEDBACK", 0x82, FIRMWARE, "seq of the last applied row", (
        Field("n", U8, "wheel count n (1..8)"),
    ), Field("wheel", I16, "measured speed of each wheel (LSB = scale, rad/s)", count=MAX_WHEELS,
             scaled=True, unit="rad/s"),
        "Measured wheel speeds."),
)
SERIAL_RESERVED_TYPES = {0x02: "reserved (no SYNC on serial: a SETPOINT carries the whole tick)"}
SERIAL_MAX_DECODED = max(m.max_size for m in SERIAL_MESSAGES)
# COBS adds one code byte per started run of 254 bytes; every frame here is < 254.
SERIAL_MAX_ENCODED = SERIAL_MAX_DECODED + 1
SERIAL_DELIMITERS = 2  # on the wire every frame is 0x00, its COBS bytes, 0x00 (protocol 3)
SERIAL_MAX_FRAME = SERIAL_MAX_ENCODED + SERIAL_DELIMITERS

CAN_BY_NAME = {m.name: m for m in CAN_MESSAGES}
CAN_BY_OFFSET = {m.id_offset: m for m in CAN_MESSAGES}
SERIAL_BY_NAME = {m.name: m for m in SERIAL_MESSAGES}
SERIAL_BY_TYPE = {m.type_code: m for m in SERIAL_MESSAGES}
CONTROL_BY_CODE = {int(v.code): v for v in CONTROL_VARIANTS}
STATUS_BY_CODE = {int(v.code): v for v in STATUS_VARIANTS}
CAN_ID_SPAN = max(m.id_offset for m in CAN_MESSAGES) + 1
# ids B..B+7 belong to the protocol.
RESERVED_ID_SPAN = 8
# the highest base id whose whole block B..B+7 still has 11-bit ids
MAX_BASE_ID = MAX_STANDARD_ID + 1 - max(CAN_ID_SPAN, RESERVED_ID_SPAN)


@dataclass(frozen=True)
class CrcSpec:
    """Rocksoft-model parameters of a CRC, with its check value over b"123456789"."""

    name: str
    width: int
    poly: int
    init: int
    refin: bool
    refout: bool
    xorout: int
    check: int


CRC8 = CrcSpec("CRC-8 (SMBus)", 8, 0x07, 0x00, False, False, 0x00, 0xF4)
CRC16 = CrcSpec("CRC-16/CCITT-FALSE", 16, 0x1021, 0xFFFF, False, False, 0x0000, 0x29B1)
CRC_CHECK_INPUT = b"123456789"


def frames_per_tick(n_wheels: int) -> int:
    """Setpoint frames per CAN tick for ``n_wheels`` (1..8), SYNC not counted."""
    return (n_wheels + WHEELS_PER_CAN_FRAME - 1) // WHEELS_PER_CAN_FRAME
