"""Cross-language test: tests/c/omni_cross.c, built with gcc against the generated
c/omni_protocol.h, decodes frames made by the Python codec (CAN frames, a serial
byte stream with corrupted frames in it); its output must equal Python's decoding."""

from __future__ import annotations

import random
import struct
import subprocess
from pathlib import Path

import numpy as np
import pytest

from firmware_protocol import (WATCHDOG_MS, CanFeedback, CanLatch, CanSetpoint, CanStop, CanSync,
                               ConfigResult, ControlClear, ControlConfigB, DecodeError, Flag, Mode,
                               ReceiverState, SerialControl, SerialFeedback, SerialSetpoint, SerialStatus,
                               SerialStop, StatusEchoA, StatusEchoB, StatusFlag, StatusState,
                               SerialStreamDecoder, StopReason, cobs_encode, crc8, crc16_ccitt_false,
                               decode_can_frame, decode_serial_frame, encode_can_feedback,
                               encode_can_frame, encode_can_stop, encode_can_ticks, encode_serial_frame,
                               encode_serial_stop, encode_serial_ticks)
from firmware_protocol.variants import pack_variant

REPO = Path(__file__).resolve().parent.parent
HEADER_DIR = REPO / "firmware_protocol" / "c"
SOURCE = REPO / "tests" / "c" / "omni_cross.c"
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wshadow", "-Wconversion",
          "-Wsign-conversion", "-O1"]

pytestmark = pytest.mark.usefixtures("gcc_tool")


@pytest.fixture(scope="module")
def omni_cross(tmp_path_factory) -> Path:
    exe = tmp_path_factory.mktemp("c") / "omni_cross"
    proc = subprocess.run(["gcc", *CFLAGS, f"-I{HEADER_DIR}", str(SOURCE), "-o", str(exe)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


def run(exe: Path, *args: str, data: bytes) -> list[str]:
    proc = subprocess.run([str(exe), *args], input=data, capture_output=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return proc.stdout.decode().splitlines()


def wheels(values) -> str:
    return "".join(f" {int(v)}" for v in values)


# ---- CAN ------------------------------------------------------------------------------

def python_frame_line(arbitration_id: int, data: bytes, base_id: int) -> str:
    try:
        m = decode_can_frame(arbitration_id, data, base_id)
    except DecodeError:
        return "FRAME ERROR"
    if isinstance(m, (CanSetpoint, CanFeedback)):
        kind = "SETPOINT" if isinstance(m, CanSetpoint) else "FEEDBACK"
        return f"FRAME {kind} {m.first_wheel}{wheels(m.wheel_lsb)}"
    if isinstance(m, CanSync):
        return f"FRAME SYNC {m.seq} {int(m.flags)} {m.crc8}"
    if isinstance(m, CanStop):
        return f"FRAME STOP {int(m.reason)}"
    return f"FRAME {'STATUS' if arbitration_id - base_id == 6 else 'CONTROL'} {pack_variant(m).hex()}"


def python_can_lines(frames, n_wheels: int, base_id: int) -> list[str]:
    latch, lines = CanLatch(n_wheels, base_id), []
    for arbitration_id, data in frames:
        lines.append(python_frame_line(arbitration_id, data, base_id))
        stops = latch.stop_count
        applied = latch.feed(arbitration_id, data)
        if applied is not None:
            lines.append(f"APPLIED {applied.seq} {int(applied.flags)}{wheels(applied.wheel_lsb)}"
                         f" OUT{wheels(latch.output_lsb)}")
        elif latch.stop_count != stops:
            lines.append(f"STOPPED {int(latch.stop_reason)}")
    e = latch.errors
    lines.append(f"LATCH crc={e.crc} missing_setpoint={e.missing_setpoint} bad_length={e.bad_length} "
                 f"unknown_id={e.unknown_id} seq_gap={e.seq_gap} applied={latch.applied_count} "
                 f"stops={latch.stop_count}")
    return lines


def corrupted_can_stream(n_wheels: int, base_id: int, seed: int) -> list[tuple[int, bytes]]:
    """Ticks of a sinusoid table with every kind of fault a bus can deliver."""
    rng = random.Random(seed)
    t = np.arange(60) / 60.0
    table = np.round(32767 * np.sin(2 * np.pi * (t[:, None] + np.arange(n_wheels) / n_wheels))).astype(np.int16)
    flags = np.full(60, Flag.ENABLE, np.uint8)
    flags[-1] |= Flag.LAST
    ticks = encode_can_ticks(table, 65500, flags, base_id)  # seq wraps through 0
    frames: list[tuple[int, bytes]] = []
    for row in range(ticks.rows):
        tick = ticks.tick(row)
        fault = rng.randrange(12)
        if fault == 0:  # a flipped bit in a setpoint payload
            i, d = tick[0]
            bad = bytearray(d)
            bad[rng.randrange(8)] ^= 1 << rng.randrange(8)
            tick[0] = (i, bytes(bad))
        elif fault == 1:  # a lost setpoint frame
            del tick[rng.randrange(len(tick) - 1)]
        elif fault == 2:  # a lost SYNC: the next applied tick shows a seq gap
            del tick[-1]
        elif fault == 3:  # wrong DLC
            i, d = tick[-1]
            tick[-1] = (i, d[:3])
        elif fault == 4:  # other traffic, the reserved id, firmware frames
            tick.insert(0, (base_id + 7, b"\x01\x02"))
            tick.insert(0, (base_id - 1 if base_id else base_id + 8, bytes(8)))
            tick.append(encode_can_frame(StatusState(ReceiverState.ARMED, StatusFlag(1), 0, row, 3), base_id))
            tick.append(encode_can_frame(ControlClear(row), base_id))
            tick.append((base_id + 7, bytes([2, 1, 2])))  # CONFIG_B cut short
            tick.append((base_id + 6, bytes([9]) + bytes(7)))  # unknown STATUS kind
            tick += encode_can_feedback(list(range(n_wheels)), base_id)
        frames += tick
        if row == 40:  # a STOP mid-stream, then the stream goes on (re-arms on ENABLE)
            frames.append(encode_can_stop(StopReason.OPERATOR_ABORT, base_id))
    frames.append((base_id + 3, b"\x09"))  # unknown reason still stops
    frames.append(encode_can_stop(StopReason.END_OF_TABLE, base_id))
    return frames


@pytest.mark.parametrize("n_wheels, base_id, seed", [(3, 0x100, 1), (4, 0x100, 2), (5, 0x7F0, 3),
                                                     (8, 0x000, 4), (4, 0x321, 5)])
def test_c_latch_agrees_with_python_on_a_faulty_can_stream(omni_cross, n_wheels, base_id, seed):
    frames = corrupted_can_stream(n_wheels, base_id, seed)
    text = "".join(f"{i:x} {d.hex() or '-'}\n" for i, d in frames).encode()
    expected = python_can_lines(frames, n_wheels, base_id)
    assert run(omni_cross, "can", str(n_wheels), hex(base_id), data=text) == expected
    summary = expected[-1]
    assert "applied=0" not in summary and "crc=0 " not in summary and "seq_gap=0 " not in summary


# ---- serial ---------------------------------------------------------------------------

def python_serial_lines(stream: bytes) -> list[str]:
    decoder = SerialStreamDecoder()
    lines = []
    for m in decoder.feed(stream):
        if isinstance(m, SerialSetpoint):
            lines.append(f"SETPOINT {m.seq} {int(m.flags)} {len(m.wheel_lsb)}{wheels(m.wheel_lsb)}")
        elif isinstance(m, SerialStop):
            lines.append(f"STOP {m.seq} {int(m.reason)}")
        elif isinstance(m, SerialFeedback):
            lines.append(f"FEEDBACK {m.seq} {len(m.wheel_lsb)}{wheels(m.wheel_lsb)}")
        elif isinstance(m, SerialStatus):
            lines.append(f"STATUS {m.seq} {pack_variant(m.page).hex()}")
        else:
            lines.append(f"CONTROL {m.seq} {pack_variant(m.op).hex()}")
    e = decoder.errors
    lines.append(f"ERRORS cobs={e.cobs} truncated={e.truncated} oversize={e.oversize} crc={e.crc} "
                 f"unknown_type={e.unknown_type} frames={decoder.frames}")
    return lines


def with_crc(body: bytes) -> bytes:
    return cobs_encode(body + crc16_ccitt_false(body).to_bytes(2, "little")) + b"\x00"


def corrupted_serial_stream(n_wheels: int, seed: int) -> bytes:
    rng = random.Random(seed)
    t = np.arange(80) / 80.0
    table = np.round(32767 * np.cos(2 * np.pi * (t[:, None] * 3 + np.arange(n_wheels) / n_wheels)))
    frames = encode_serial_ticks(table.astype(np.int16), 65530, Flag.ENABLE)
    faults = [
        lambda f: f[: rng.randrange(1, len(f) - 1)] + b"\x00",  # cut short
        lambda f: f[:-3] + bytes([f[-3] ^ 0x40 or 1]) + f[-2:],  # a flipped CRC/data bit
        lambda f: bytes(rng.randrange(1, 256) for _ in range(rng.randrange(1, 40))) + b"\x00" + f,
        lambda f: b"\x11" * 100 + b"\x00" + f,  # a run with no delimiter
        lambda f: with_crc(bytes([0x42, 1, 0, 7])) + f,  # unknown type, valid CRC
        lambda f: with_crc(bytes([0x01, 1, 0, 1, 3]) + bytes(4)) + f,  # n = 3, 2 wheels
        lambda f: with_crc(bytes([0x01, 1, 0, 1, 1]) + bytes(6)) + f,  # n = 1, 3 wheels
        lambda f: b"\x00\x00" + f,  # idle fill is not an error
        lambda f: f[:-1],  # a lost delimiter: merges with the next frame
        lambda f: encode_serial_frame(SerialControl(3, ControlConfigB(7, 40, 0.01))) + f,
        lambda f: with_crc(bytes([0x05, 1, 0, 9, 1, 2])) + f,  # unknown opcode, valid CRC
        lambda f: with_crc(bytes([0x05, 1, 0, 5, 1])) + f,  # CLEAR one byte short
        lambda f: with_crc(bytes([0x81, 1, 0, 0]) + bytes(8)) + f,  # STATE page one byte long
    ]
    out = bytearray()
    for frame in frames:
        out += faults[rng.randrange(len(faults))](frame) if rng.random() < 0.35 else frame
    out += encode_serial_frame(SerialStatus(9, StatusEchoB(ConfigResult.SCALE, 40, 0.001)))
    out += encode_serial_frame(SerialFeedback(9, tuple(range(-n_wheels, 0))))
    out += encode_serial_stop(80, StopReason.END_OF_TABLE)
    return bytes(out)


@pytest.mark.parametrize("n_wheels, seed", [(1, 1), (3, 2), (4, 3), (8, 4)])
def test_c_serial_decoder_agrees_with_python_on_a_corrupted_stream(omni_cross, n_wheels, seed):
    stream = corrupted_serial_stream(n_wheels, seed)
    expected = python_serial_lines(stream)
    assert run(omni_cross, "serial", data=stream) == expected
    assert expected[-2].startswith("STOP") and "frames=0" not in expected[-1]
    errors = dict(kv.split("=") for kv in expected[-1].split()[1:])
    assert int(errors["crc"]) + int(errors["cobs"]) + int(errors["truncated"]) > 0


def test_every_serial_error_kind_is_counted_alike(omni_cross):
    stream = b"".join(corrupted_serial_stream(4, seed) for seed in range(10, 16))
    expected = python_serial_lines(stream)
    assert run(omni_cross, "serial", data=stream) == expected
    errors = {k: int(v) for k, v in (kv.split("=") for kv in expected[-1].split()[1:])}
    assert all(errors[k] > 0 for k in ("cobs", "truncated", "oversize", "crc", "unknown_type")), errors


# ---- CRC and the firmware's own encoders ----------------------------------------------

@pytest.mark.parametrize("data", [b"123456789", b"", bytes(range(256)), bytes(1000),
                                  bytes(random.Random(7).randrange(256) for _ in range(333))])
def test_c_crcs_equal_python(omni_cross, data):
    assert run(omni_cross, "crc", data=data) == [f"{crc8(data):02X} {crc16_ccitt_false(data):04X}"]


@pytest.mark.parametrize("page, seq", [(StatusState(ReceiverState.DISARMED, StatusFlag(0), 0, 0, 0), 0),
                                       (StatusState(ReceiverState.LATCHED, StatusFlag(255), 31, 65535, 65534), 253)])
def test_c_packed_status_frames_decode_in_python(omni_cross, page, seq):
    fields = [int(page.state), int(page.status), int(page.errors), page.boot_id, page.session, seq]
    command = "STATE " + " ".join(map(str, fields)) + "\nFEEDBACK -32768 32767 -1 7\n"
    serial_hex, can_hex, feedback_hex = run(omni_cross, "pack", data=command.encode())
    assert bytes.fromhex(serial_hex) == encode_serial_frame(SerialStatus(seq, page))
    assert bytes.fromhex(serial_hex)[0] == 0 == bytes.fromhex(serial_hex)[-1]
    assert decode_serial_frame(bytes.fromhex(serial_hex)[1:-1]) == SerialStatus(seq, page)
    assert decode_can_frame(0x106, bytes.fromhex(can_hex)) == page
    assert decode_can_frame(0x104, bytes.fromhex(feedback_hex)) == CanFeedback(0, (-32768, 32767, -1, 7))


@pytest.mark.parametrize("scale", [0.01, 0.001, 1.5e-7, 3.0e38])
def test_c_packs_the_echo_pages_bit_exact(omni_cross, scale):
    bits = struct.unpack("<I", struct.pack("<f", scale))[0]
    command = f"ECHO 2 3 {int(Mode.LIVE | Mode.BUFFERED)} 4294967295 {int(ConfigResult.RATE)} 65535 {bits}\n"
    a_hex, b_hex = run(omni_cross, "pack", data=command.encode())
    assert decode_can_frame(0x106, bytes.fromhex(a_hex)) == StatusEchoA(2, 3, Mode.LIVE | Mode.BUFFERED, 2**32 - 1)
    echo_b = decode_can_frame(0x106, bytes.fromhex(b_hex))
    assert echo_b == StatusEchoB(ConfigResult.RATE, 65535, struct.unpack("<f", struct.pack("<f", scale))[0])


@pytest.mark.parametrize("last_ms, now_ms, expired", [
    (1000, 1000 + WATCHDOG_MS, 0),
    (1000, 1000 + WATCHDOG_MS + 1, 1),
    (0xFFFFFFF0, 0xFFFFFFF0 + WATCHDOG_MS - 0x100000000, 0),  # counter wrapped, within the limit
    (0xFFFFFFF0, 0xFFFFFFF0 + WATCHDOG_MS + 1 - 0x100000000, 1),
])
def test_c_watchdog_is_wrap_safe(omni_cross, last_ms, now_ms, expired):
    assert run(omni_cross, "watchdog", str(last_ms), str(now_ms), data=b"") == [str(expired)]


@pytest.mark.parametrize("seed", range(3))
def test_c_and_python_agree_on_random_noise_with_frames_in_it(omni_cross, seed):
    rng = random.Random(seed)
    chunks = []
    for _ in range(300):
        if rng.random() < 0.5:
            chunks.append(bytes(rng.choice((0, rng.randrange(256))) for _ in range(rng.randrange(1, 40))))
        else:
            chunks.append(encode_serial_stop(rng.randrange(65536), rng.randrange(256)))
    stream = b"".join(chunks)
    assert run(omni_cross, "serial", data=stream) == python_serial_lines(stream)
