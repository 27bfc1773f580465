"""The c-segments header and c/omni_segments.h compiled by gcc: the C evaluator against the Python
one on every tick, the boot CRC check, the player, the bin-segments blob read back by the C reader
and by an independent Python reader, one definition, two prefixes, C++ and 32-bit builds."""

from __future__ import annotations

import shutil
import struct
import subprocess
import zlib
from pathlib import Path

import numpy as np
import pytest

from firmware_protocol.segdumps import SegmentsDump, body_crc32, segments_bin, segments_c_header
from firmware_protocol.segments import WheelCursor
from streamer.mission import load_mission
from streamer.segments import SegmentFit, fit_payload
from streamer.tablebuild import build_table
from tests.helpers import EXAMPLES
from tests.segbinreader import read_segments_blob

C_DIR = Path(__file__).parent / "c"
HEADER_DIR = Path(__file__).resolve().parent.parent / "firmware_protocol" / "c"
GCC = shutil.which("gcc")
pytestmark = pytest.mark.skipif(GCC is None, reason="gcc not installed")
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wshadow", "-Wconversion",
          "-Wsign-conversion", "-O1"]


def example_payload(name: str) -> np.ndarray:
    return build_table(load_mission(EXAMPLES / f"{name}.toml"))[0].payload_lsb()


def rough_payload() -> np.ndarray:
    rng = np.random.default_rng(21)
    t = np.arange(3000)
    smooth = 9000 * np.sin(t / 300.0)
    return np.column_stack([np.rint(smooth), rng.integers(-32768, 32768, t.size),
                            np.where(t < 1500, 32767, -32768), np.rint(smooth / 7) * (t % 400 < 200)]
                           ).astype(np.int16)


def dump_of(payload: np.ndarray, step: int = 40) -> tuple[SegmentsDump, SegmentFit]:
    fit = fit_payload(payload)
    crc = zlib.crc32(payload.astype("<i2").tobytes())
    return SegmentsDump(fit.words(), rows=fit.rows, wheels=fit.n_wheels, rate_hz=1000.0,
                        scale_radps_per_lsb=0.01, accel_step_lsb=step, table_crc32=crc), fit


def header_of(dump: SegmentsDump, prefix: str = "omni") -> str:
    return segments_c_header(dump, max_speed_lsb=6000, prefix=prefix, comments=["test"])


def build(tmp_path: Path, sources: list[Path], exe_name: str, *flags: str,
          compiler: tuple[str, ...] = ("gcc", "-std=c99")) -> Path:
    exe = tmp_path / exe_name
    proc = subprocess.run([*compiler, *CFLAGS[1:], *flags, "-I", str(tmp_path), "-I", str(HEADER_DIR),
                           *map(str, sources), "-o", str(exe)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


def run(exe: Path, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=120)


def c_values(tmp_path: Path, header: str) -> tuple[list[str], np.ndarray, np.ndarray]:
    """(the first line's fields, the values of every tick, the values held after the end)."""
    (tmp_path / "omni_segments_table.h").write_text(header)
    proc = run(build(tmp_path, [C_DIR / "test_segments.c"], "segments"), "values")
    assert proc.returncode == 0, proc.stdout[:200] + proc.stderr
    lines = proc.stdout.splitlines()
    end = next(i for i, line in enumerate(lines) if line.startswith("end "))
    ticks = np.array([[int(v) for v in line.split()] for line in lines[1:end]])
    assert int(lines[end].split()[1]) == len(ticks)
    return lines[0].split(), ticks, np.array([int(v) for v in lines[end + 1].split()])


@pytest.mark.parametrize("name", ["fig2", "table2", "table3", "rough"])
def test_the_c_evaluator_gives_the_python_values_at_every_tick(tmp_path: Path, name: str) -> None:
    payload = rough_payload() if name == "rough" else example_payload(name)
    dump, fit = dump_of(payload)
    first, ticks, held = c_values(tmp_path, header_of(dump))
    expected = fit.values()
    np.testing.assert_array_equal(ticks, expected)       # C == Python, exactly
    assert np.abs(ticks - payload.astype(np.int64)).max() <= 1  # both within 1 LSB of the table
    np.testing.assert_array_equal(held, expected[-1])    # after the end: the last values, held
    output_crc = zlib.crc32(expected.astype("<i2").tobytes())
    assert first == ["check", "1", "start", "0", "crc", f"0x{body_crc32(dump.body):08x}",
                     "output", f"0x{output_crc:08x}"]


def test_a_wheel_cursor_fed_piece_by_piece_with_gaps_is_the_python_cursor(tmp_path: Path) -> None:
    dump, fit = dump_of(example_payload("table2"))
    (tmp_path / "omni_segments_table.h").write_text(header_of(dump))
    exe = build(tmp_path, [C_DIR / "test_segments.c"], "segments")
    for wheel, pieces in enumerate(fit.wheels):
        proc = run(exe, "cursor", str(wheel))
        assert proc.returncode == 0 and proc.stdout.endswith("end\n"), proc.stderr
        cursor, expected = WheelCursor(), []
        for index, piece in enumerate(pieces):
            cursor.load(piece.words())
            ended = False
            while not ended:
                value, ended = cursor.tick()
                expected.append(value)
            cursor.load(None)
            expected += [cursor.tick()[0] for _ in range(index % 3)]  # held while no piece
        assert [int(v) for v in proc.stdout.split()[:-1]] == expected
        assert len(expected) == fit.rows + sum(i % 3 for i in range(len(pieces)))


def test_the_boot_check_catches_an_edited_word(tmp_path: Path) -> None:
    dump, _fit = dump_of(example_payload("fig2"))
    text = header_of(dump)
    word = f"0x{int(dump.body[3]):08x}u"
    edited = text.replace(word, f"0x{int(dump.body[3]) ^ 0x100:08x}u", 1)
    assert edited != text
    (tmp_path / "omni_segments_table.h").write_text(edited)
    proc = run(build(tmp_path, [C_DIR / "test_segments.c"], "segments"), "values")
    assert proc.returncode == 1 and proc.stdout.startswith("check 0 ")


def test_the_header_defines_the_table_conventions() -> None:
    payload = example_payload("fig2")
    dump, fit = dump_of(payload)
    text = header_of(dump, prefix="left")
    for line in ("#define LEFT_SEGMENTS_RATE_HZ 1000", f"#define LEFT_SEGMENTS_ROWS {fit.rows}",
                 "#define LEFT_SEGMENTS_WHEELS 3", "#define LEFT_SEGMENTS_SCALE 0.01f",
                 f"#define LEFT_SEGMENTS_CRC32 0x{body_crc32(dump.body):08x}u",
                 f"#define LEFT_SEGMENTS_TABLE_CRC32 0x{dump.table_crc32:08x}u",
                 "#define LEFT_SEGMENTS_ACCEL_STEP_LSB 40u", f"#define LEFT_SEGMENTS_PIECES {fit.pieces}",
                 f"#define LEFT_SEGMENTS_WORDS {len(dump.body)}",
                 "extern const uint32_t left_segments[LEFT_SEGMENTS_WORDS];",
                 "#if defined(LEFT_SEGMENTS_IMPLEMENTATION) && !defined(LEFT_SEGMENTS_DEFINED)",
                 "const uint32_t left_segments[LEFT_SEGMENTS_WORDS] = {"):
        assert line in text, line
    assert "static const uint32_t left_segments" not in text


def play(tmp_path: Path, payload: np.ndarray, step: int, stop: int = -1) -> tuple[np.ndarray, np.ndarray]:
    dump, _fit = dump_of(payload, step)
    (tmp_path / "omni_segments_table.h").write_text(header_of(dump))
    proc = run(build(tmp_path, [C_DIR / "test_segments.c"], "player"), "player", str(stop))
    assert proc.returncode == 0, proc.stderr
    rows = np.array([[int(v) for v in line.split()] for line in proc.stdout.splitlines()])
    assert (rows[:, 0] == np.arange(len(rows))).all()
    return rows[:, 1], rows[:, 2:]


def test_the_player_follows_the_values_and_ramps_out(tmp_path: Path) -> None:
    t = np.arange(400)
    payload = np.column_stack([np.rint(1500 * np.sin(t / 60.0)) * (t > 0),
                               np.minimum(t * 9, 2400)]).astype(np.int16)   # ends at 2400
    states, out = play(tmp_path, payload, step=30)
    values = fit_payload(payload).values()
    np.testing.assert_array_equal(out[:400], values)   # within the step: played as evaluated
    assert (states[:399] == 1).all() and states[-1] == 3
    assert np.abs(np.diff(np.vstack([[0, 0], out]), axis=0)).max() <= 30
    np.testing.assert_array_equal(out[-1], 0)
    assert len(out) == 400 + 80  # 2400 / 30 ticks to ramp the second wheel out


def test_the_player_never_steps_and_a_stop_ramps_at_once(tmp_path: Path) -> None:
    payload = np.random.default_rng(5).integers(-3000, 3000, (300, 3)).astype(np.int16)
    states, out = play(tmp_path, payload, step=25, stop=120)
    assert np.abs(np.diff(np.vstack([[0, 0, 0], out]), axis=0)).max() <= 25
    assert (states[120:-1] == 2).all() and states[-1] == 3
    moving = np.abs(out[120:]).max(axis=1)
    assert (np.diff(moving) < 0).all() and moving[-1] == 0


# --------------------------------------------------------------------------- the blob


def blob_cases(blob: bytes) -> dict[str, tuple[bytes, int]]:
    """name -> (corrupted blob, the OMNI_SEG_* code the C must give)."""
    body = blob[32:]

    def with_body(new: bytes, wheels: int | None = None, rows: int | None = None) -> bytes:
        head = bytearray(blob[:32])
        head[20:24] = struct.pack("<I", zlib.crc32(new))
        if wheels is not None:
            head[6:8] = struct.pack("<H", wheels)
        if rows is not None:
            head[8:12] = struct.pack("<I", rows)
        return bytes(head) + new

    def patch(offset: int, value: bytes) -> bytes:
        return blob[:offset] + value + blob[offset + len(value):]

    first_head = struct.unpack("<I", body[4:8])[0]
    return {
        "short": (blob[:28], 6), "not-words": (blob + b"\0", 6), "magic": (patch(0, b"OMNT"), 7),
        "version": (patch(4, b"\x02\x00"), 8), "reserved": (patch(30, b"\x01\x00"), 8),
        "rate": (patch(12, bytes(4)), 9), "scale-nan": (patch(16, np.float32("nan").tobytes()), 10),
        "scale-neg": (patch(16, np.float32(-0.01).tobytes()), 10), "scale-zero": (patch(16, bytes(4)), 10),
        "crc": (patch(40, bytes([blob[40] ^ 1])), 11),
        "wheels-0": (with_body(body, wheels=0), 1), "wheels-9": (with_body(body, wheels=9), 1),
        "body-short": (with_body(body[:-4]), 2), "zero-length": (
            with_body(body[:4] + struct.pack("<I", first_head & ~0x7FFF) + body[8:]), 3),
        "rows": (with_body(body, rows=struct.unpack("<I", blob[8:12])[0] + 1), 4),
        "left-over": (with_body(body + bytes(4)), 5),
    }


def test_the_blob_reads_back_with_both_readers_and_bad_blobs_are_refused(tmp_path: Path) -> None:
    payload = example_payload("table2")
    dump, fit = dump_of(payload)
    blob = segments_bin(dump)
    raw = read_segments_blob(blob)  # the independent reader of the documented layout
    assert (raw.version, raw.wheels, raw.rows, raw.rate_mhz, raw.accel_step) == (1, 3, fit.rows, 1_000_000, 40)
    assert raw.scale == np.float32(0.01) and raw.table_crc32 == dump.table_crc32
    assert [[(p.length, p.shifts, p.coeffs) for p in w] for w in raw.pieces] == \
        [[(p.length, p.shifts, p.coeffs) for p in w] for w in fit.wheels]
    assert len(blob) == 32 + fit.body_bytes
    exe = build(tmp_path, [C_DIR / "test_segments_bin.c"], "bin")

    def read(data: bytes) -> subprocess.CompletedProcess:
        (tmp_path / "s.bin").write_bytes(data)
        return run(exe, str(tmp_path / "s.bin"))

    proc = read(blob)
    assert proc.returncode == 0, proc.stdout[:200]
    lines = proc.stdout.splitlines()
    scale_bits = int.from_bytes(np.float32(0.01).tobytes(), "little")
    assert lines[0] == (f"ok 1 3 {fit.rows} 1000000 0x{scale_bits:08x} 0x{body_crc32(dump.body):08x} "
                        f"0x{dump.table_crc32:08x} 40")
    np.testing.assert_array_equal(np.array([[int(v) for v in ln.split()] for ln in lines[1:]]), fit.values())
    for name, (data, code) in blob_cases(blob).items():
        proc = read(data)
        assert (proc.returncode, proc.stdout.strip()) == (1, f"error {code}"), name


# --------------------------------------------------------------------------- builds


USER_C = '''#include "left.h"
#include "right.h"
int omni_user(int i);
int omni_user(int i) { return (int)left_segments[i] + (int)RIGHT_SEGMENTS_WHEELS; }
'''
TWO_C = '''#include <stdio.h>
#define OMNI_SEG_MAX_WHEELS 4u
#define LEFT_SEGMENTS_IMPLEMENTATION
#include "left.h"
#define RIGHT_SEGMENTS_IMPLEMENTATION
#include "right.h"
int omni_user(int i);
int main(void)
{
    omni_seg_state_t a, b;
    int16_t v[4];
    unsigned long n = 0u;
    int ok = left_segments_start(&a) == OMNI_SEG_OK && right_segments_start(&b) == OMNI_SEG_OK
             && left_segments_check() && right_segments_check();
    while (omni_seg_next(&b, v)) {
        n++;
    }
    printf("ok=%d ticks=%lu out=%d user=%d\\n", ok, n, (int)v[3], omni_user(0) > 0);
    return ok ? 0 : 1;
}
'''


def test_two_prefixes_in_one_program_each_defined_once(tmp_path: Path) -> None:
    left, _ = dump_of(example_payload("fig2"))
    right_payload = rough_payload()
    right, _ = dump_of(right_payload)
    (tmp_path / "left.h").write_text(header_of(left, "left"))
    (tmp_path / "right.h").write_text(header_of(right, "right"))
    (tmp_path / "user.c").write_text('#define OMNI_SEG_MAX_WHEELS 4u\n' + USER_C)
    (tmp_path / "two.c").write_text(TWO_C)
    exe = build(tmp_path, [tmp_path / "two.c", tmp_path / "user.c"], "two")
    proc = run(exe)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.strip() == f"ok=1 ticks={len(right_payload)} out={right_payload[-1, 3]} user=1"
    symbols = subprocess.run(["nm", "-S", str(exe)], capture_output=True, text=True, check=True).stdout
    sizes = [int(line.split()[1], 16) for line in symbols.splitlines() if line.endswith(" left_segments")]
    assert sizes == [4 * len(left.body)]  # one definition, of the body's size


def test_too_few_max_wheels_is_a_build_error(tmp_path: Path) -> None:
    dump, _ = dump_of(rough_payload())
    (tmp_path / "omni_segments_table.h").write_text(header_of(dump))
    (tmp_path / "small.c").write_text('#define OMNI_SEG_MAX_WHEELS 2u\n#include "omni_segments_table.h"\n'
                                      'int main(void) { return 0; }\n')
    proc = subprocess.run(["gcc", *CFLAGS, "-I", str(tmp_path), str(tmp_path / "small.c"), "-o",
                           str(tmp_path / "small")], capture_output=True, text=True)
    assert proc.returncode != 0 and "OMNI_SEG_MAX_WHEELS >= 4" in proc.stderr


@pytest.mark.parametrize("compiler", [("g++", "-std=c++17", "-x", "c++"), ("gcc", "-std=c99", "-m32")])
def test_the_header_builds_as_cpp_and_32_bit(tmp_path: Path, compiler: tuple[str, ...]) -> None:
    if shutil.which(compiler[0]) is None:
        pytest.skip(f"{compiler[0]} not installed")
    dump, fit = dump_of(example_payload("fig2"))
    (tmp_path / "omni_segments_table.h").write_text(header_of(dump))
    exe = tmp_path / "exe"
    proc = subprocess.run([*compiler, *CFLAGS[1:], "-I", str(tmp_path), str(C_DIR / "test_segments.c"),
                           "-o", str(exe)], capture_output=True, text=True)
    if "-m32" in compiler and ("cannot find" in proc.stderr or "No such file" in proc.stderr):
        pytest.skip("no 32-bit C library (apt-get install gcc-multilib)")
    assert proc.returncode == 0, proc.stderr
    out = run(exe, "values").stdout.splitlines()
    np.testing.assert_array_equal(np.array([[int(v) for v in ln.split()] for ln in out[1:1 + fit.rows]]),
                                  fit.values())
