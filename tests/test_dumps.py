"""Table dumps: C header compiled by gcc (one definition, CRC routine, player), binary blob read
back independently and by the C reader."""

from __future__ import annotations

import os
import shutil
import subprocess
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from firmware_protocol import PROTOCOL_VERSION
from firmware_protocol.dumps import DumpError, accel_step_lsb, c_header, payload_crc32, table_bin

from .binreader import read_blob
from .tools_support import ARM_GCC_FIX, GXX_FIX, require_m32, require_tool

C_DIR = Path(__file__).parent / "c"
GOLDEN = Path(__file__).parent / "golden" / "omni_table_small.h"
SMALL = np.array([[0, 1, -1], [32767, -32768, 100], [-5, 6, 7], [8, -9, 10]], dtype=np.int16)
HEADER_DIR = Path(__file__).resolve().parent.parent / "firmware_protocol" / "c"
GCC = shutil.which("gcc") or "gcc"
needs_gcc = pytest.mark.usefixtures("gcc_tool")
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wshadow", "-Wconversion",
          "-Wsign-conversion", "-O1"]
SHA = "0123456789abcdef" * 4


def header(payload: np.ndarray, **kwargs) -> str:
    args = dict(rate_hz=1000, scale_radps_per_lsb=0.01, accel_step_lsb=40, max_speed_lsb=6000,
                mission_sha256=SHA) | kwargs
    return c_header(payload, **args)


def small_header() -> str:
    return header(SMALL, comments=["golden test table"])


def test_c_header_matches_the_golden_file() -> None:
    # regenerate: OMNISTREAM_REGEN_GOLDEN=1 python3 -m pytest tests/test_dumps.py -k golden
    if os.environ.get("OMNISTREAM_REGEN_GOLDEN"):
        GOLDEN.write_text(small_header())
    assert small_header() == GOLDEN.read_text()


def build(tmp_path: Path, sources: list[str], exe_name: str, *flags: str) -> Path:
    exe = tmp_path / exe_name
    proc = subprocess.run([GCC, *CFLAGS, *flags, "-I", str(tmp_path), "-I", str(HEADER_DIR),
                           *(str(C_DIR / s) for s in sources), "-o", str(exe)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return exe


def build_and_run(text: str, tmp_path: Path) -> subprocess.CompletedProcess:
    (tmp_path / "omni_table.h").write_text(text)
    exe = build(tmp_path, ["test_table.c", "test_table_unused.c"], "test_table")
    return subprocess.run([str(exe)], capture_output=True, text=True, timeout=30)


def summary(payload: np.ndarray, rate_mhz: int, scale: float) -> str:
    return (f"rows={payload.shape[0]} wheels={payload.shape[1]} rate_mhz={rate_mhz} "
            f"scale={float(np.float32(scale)):.9g} protocol={PROTOCOL_VERSION} crc=0x{payload_crc32(payload):08x} "
            f"sum={int(payload.astype(np.int64).sum())} first={payload[0, 0]} last={payload[-1, -1]}")


@needs_gcc
@pytest.mark.parametrize("shape,rate_hz,scale", [((4, 3), 1000.0, 0.01), ((1500, 4), 500.0, 0.002),
                                                  ((7, 8), 333.5, 1e-3)])
def test_c_header_compiles_and_its_crc_checks_out(tmp_path: Path, shape: tuple[int, int],
                                                  rate_hz: float, scale: float) -> None:
    payload = np.random.default_rng(shape[0]).integers(-32768, 32768, shape).astype(np.int16)
    proc = build_and_run(header(payload, rate_hz=rate_hz, scale_radps_per_lsb=scale), tmp_path)
    assert proc.returncode == 0, proc.stderr
    first, second = proc.stdout.strip().splitlines()
    assert first == summary(payload, round(rate_hz * 1000), scale)
    # the header's own CRC-32 routine agrees with zlib on the check string and on the table
    assert second == (f"routine check=0x{zlib.crc32(b'123456789'):08x} "
                      f"table=0x{zlib.crc32(payload.astype('<i2').tobytes()):08x}")
    assert zlib.crc32(b"123456789") == 0xCBF43926


@needs_gcc
def test_c_program_catches_an_edited_table(tmp_path: Path) -> None:
    header = small_header().replace("{-5, 6, 7}", "{-5, 6, 8}")
    proc = build_and_run(header, tmp_path)
    assert proc.returncode == 1
    assert "CRC-32 mismatch" in proc.stderr


def test_c_header_defines_what_the_spec_lists() -> None:
    text = small_header()
    for line in ("#define OMNI_TABLE_RATE_HZ 1000", "#define OMNI_TABLE_ROWS 4",
                 "#define OMNI_TABLE_WHEELS 3", "#define OMNI_TABLE_SCALE 0.01f",
                 f"#define OMNI_TABLE_CRC32 0x{zlib.crc32(SMALL.astype('<i2').tobytes()):08x}u",
                 f"#define OMNI_PROTOCOL_VERSION {PROTOCOL_VERSION}", "#define OMNI_TABLE_RATE_MHZ 1000000ul",
                 "#define OMNI_TABLE_ACCEL_STEP_LSB 40u", "#define OMNI_TABLE_MAX_SPEED_LSB 6000u",
                 "#define OMNI_TABLE_PEAK_LSB 32768u", "#define OMNI_TABLE_DURATION_MS 3ul",
                 f'#define OMNI_TABLE_MISSION_SHA256 "{SHA}"',
                 "#define OMNI_CRC32_CHECK 0xCBF43926u",
                 "extern const int16_t omni_table[OMNI_TABLE_ROWS][OMNI_TABLE_WHEELS];",
                 "const int16_t omni_table[OMNI_TABLE_ROWS][OMNI_TABLE_WHEELS] = {"):
        assert line in text
    assert "static const int16_t omni_table" not in text


def test_bin_blob_reads_back_with_the_independent_reader() -> None:
    blob = read_blob(table_bin(SMALL, rate_hz=1000, scale_radps_per_lsb=0.01))
    assert (blob.version, blob.wheels, blob.rows, blob.rate_mhz) == (1, 3, 4, 1_000_000)
    assert blob.scale == pytest.approx(0.01, rel=1e-7)
    np.testing.assert_array_equal(blob.payload, SMALL)


@settings(max_examples=40, deadline=None)
@given(payload=hnp.arrays(np.int16, hnp.array_shapes(min_dims=2, max_dims=2, max_side=40)),
       rate_mhz=st.integers(1, 2**32 - 1), scale=st.floats(1e-6, 1e3))
def test_bin_round_trip(payload: np.ndarray, rate_mhz: int, scale: float) -> None:
    data = table_bin(payload, rate_hz=rate_mhz / 1000.0, scale_radps_per_lsb=scale)
    blob = read_blob(data)
    assert (blob.rows, blob.wheels, blob.rate_mhz) == (*payload.shape, rate_mhz)
    assert blob.scale == np.float32(scale)
    assert blob.crc32 == payload_crc32(payload)
    np.testing.assert_array_equal(blob.payload, payload)


@pytest.mark.parametrize("kwargs,match", [
    (dict(payload_lsb=SMALL.astype(np.int32)), "int16"),
    (dict(payload_lsb=SMALL[0]), "shape"),
    (dict(crc32=0x1234), "does not match"),
    (dict(rate_hz=0.0), "rate_hz"),
    (dict(scale_radps_per_lsb=float("nan")), "scale"),
])
@pytest.mark.parametrize("writer", [c_header, table_bin])
def test_bad_dump_parameters_are_refused(writer, kwargs: dict, match: str) -> None:
    args = dict(payload_lsb=SMALL, rate_hz=1000.0, scale_radps_per_lsb=0.01) | kwargs
    if writer is c_header:
        args |= dict(accel_step_lsb=40, max_speed_lsb=6000)
    payload = args.pop("payload_lsb")
    with pytest.raises(DumpError, match=match):
        writer(payload, **args)


@pytest.mark.parametrize("kwargs,match", [
    (dict(prefix="Left"), "prefix"), (dict(prefix="9x"), "prefix"), (dict(prefix="a-b"), "prefix"),
    (dict(accel_step_lsb=0), "accel step"), (dict(max_speed_lsb=-1), "max speed"),
    (dict(mission_sha256="xyz"), "mission hash"),
])
def test_bad_header_parameters_are_refused(kwargs: dict, match: str) -> None:
    with pytest.raises(DumpError, match=match):
        header(SMALL, **kwargs)


@settings(max_examples=200, deadline=None)
@given(accel=st.floats(1e-3, 1e5), gear=st.floats(0.01, 100), rate=st.floats(1, 1e5),
       scale=st.floats(1e-5, 1.0))
def test_accel_step_is_the_largest_whole_lsb_within_the_limit(accel: float, gear: float,
                                                              rate: float, scale: float) -> None:
    step = accel_step_lsb(accel, gear, rate, scale)
    limit_radps = accel * gear / rate  # at the motor, per tick
    assert 1 <= step <= 0xFFFF
    if step > 1 and step < 0xFFFF:  # 1 and 65535 are the clamps
        assert step * scale <= limit_radps * (1 + 1e-9)
        assert limit_radps < (step + 1) * scale * (1 - 1e-9)


# --------------------------------------------------------------------------- firmware-grade header


def nm_symbols(path: Path) -> list[tuple[str, str, int]]:
    """(kind, name, size) of every symbol nm lists with a size."""
    out = subprocess.run(["nm", "-S", str(path)], check=True, capture_output=True, text=True).stdout
    rows = []
    for line in out.splitlines():
        parts = line.split()
        if len(parts) == 4:
            rows.append((parts[2], parts[3], int(parts[1], 16)))
        elif len(parts) == 2:
            rows.append((parts[0], parts[1], 0))
    return rows


@needs_gcc
def test_a_table_in_two_translation_units_is_defined_once(tmp_path: Path) -> None:
    payload = np.random.default_rng(7).integers(-3000, 3000, (8192, 4)).astype(np.int16)  # 64 KB
    (tmp_path / "omni_table.h").write_text(header(payload))
    objects = []
    for source in ("test_table.c", "test_table_unused.c", "test_table_user.c"):
        obj = tmp_path / (source + ".o")
        src = C_DIR / source if source != "test_table_user.c" else tmp_path / source
        if source == "test_table_user.c":
            src.write_text('#include "omni_table.h"\nint omni_user(int r);\n'
                           'int omni_user(int r) { return omni_table[r][0]; }\n')
        proc = subprocess.run([GCC, *CFLAGS, "-c", "-I", str(tmp_path), str(src), "-o", str(obj)],
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        objects.append(obj)
    kinds = [[kind for kind, name, _ in nm_symbols(obj) if name == "omni_table"] for obj in objects]
    assert kinds == [["R"], [], ["U"]]  # defined by the IMPLEMENTATION file, referenced by a user
    exe = tmp_path / "linked"
    subprocess.run([GCC, *map(str, objects), "-o", str(exe)], check=True)
    defined = [(kind, size) for kind, name, size in nm_symbols(exe) if name == "omni_table"]
    assert defined == [("R", payload.nbytes)]
    text, data, _bss = map(int, subprocess.run(["size", str(exe)], check=True, capture_output=True,
                                               text=True).stdout.splitlines()[1].split()[:3])
    assert payload.nbytes <= text + data < 2 * payload.nbytes  # one copy, not two


def play(tmp_path: Path, payload: np.ndarray, step: int, stop_tick: int = -1,
         start: tuple[int, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
    """(states, outputs) per tick of the C player, started from ``start`` (default standstill)."""
    (tmp_path / "omni_table.h").write_text(header(payload, accel_step_lsb=step))
    exe = build(tmp_path, ["test_table_player.c"], "player")
    proc = subprocess.run([str(exe), str(stop_tick), *map(str, start)], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert lines[-1].startswith("done ")
    ticks = np.array([[int(v) for v in line.split()] for line in lines[:-1]])
    assert (ticks[:, 0] == np.arange(len(ticks))).all()
    return ticks[:, 1], ticks[:, 2:]


def max_step(start: np.ndarray, outputs: np.ndarray) -> int:
    return int(np.abs(np.diff(np.vstack([start, outputs]), axis=0)).max())


@needs_gcc
def test_the_player_plays_a_smooth_table_exactly_then_ramps_a_moving_end_to_zero(tmp_path) -> None:
    step = 25
    t = np.arange(300)
    payload = np.column_stack([np.rint(2000 * np.sin(t / 90.0)), -np.rint(15 * t),
                               np.full(300, 7)]).astype(np.int16)  # last row 1761, -4485, 7
    payload[0] = 0
    assert np.abs(np.diff(payload.astype(int), axis=0))[1:].max() <= step
    states, out = play(tmp_path, payload, step)
    # the third wheel jumps 0 -> 7 after row 0, within the step: the rows are played as they are
    np.testing.assert_array_equal(out[:300], payload)
    assert (states[:299] == 1).all() and states[-1] == 3
    assert max_step(np.zeros(3), out) <= step
    np.testing.assert_array_equal(out[-1], 0)
    # the ramp-out takes as few ticks as the step allows: ceil(4485 / 25) = 180
    assert len(out) == 300 + 180


@needs_gcc
@pytest.mark.parametrize("start,stop_tick", [((3000, -3000, 0), -1), ((0, 0, 0), 120),
                                             ((-32768, 32767, 12345), 5)])
def test_the_player_never_steps_from_any_output(tmp_path: Path, start: tuple[int, ...],
                                                stop_tick: int) -> None:
    payload = np.random.default_rng(3).integers(-500, 500, (200, 3)).astype(np.int16)  # jumpy
    step = 40
    states, out = play(tmp_path, payload, step, stop_tick, start)
    assert max_step(np.array(start), out) <= step
    np.testing.assert_array_equal(out[-1], 0)
    assert states[-1] == 3 and set(states[:-1]) <= {1, 2}
    if stop_tick >= 0:  # stopped: ramping to zero from the tick of the stop on
        assert (states[stop_tick:-1] == 2).all()
        moving = np.abs(out[stop_tick:]).max(axis=1)
        assert (np.diff(moving) < 0).all()


@needs_gcc
def test_two_prefixes_in_one_program(tmp_path: Path) -> None:
    left = np.array([[0, 0], [10, -10], [0, 0]], dtype=np.int16)
    right = np.array([[0, 0, 0, 0], [5, 6, 7, 8], [30, 0, 0, 0]], dtype=np.int16)
    (tmp_path / "left_table.h").write_text(header(left, prefix="left"))
    (tmp_path / "right_table.h").write_text(header(right, prefix="right", rate_hz=500))
    exe = build(tmp_path, ["test_table_two.c", "test_table_two_user.c"], "two")
    proc = subprocess.run([str(exe)], capture_output=True, text=True, timeout=30)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert proc.stdout.strip() == "left=1 right=1 rows=3,3 wheels=2,4 user=30"


@needs_gcc
@pytest.mark.parametrize("compiler", [["g++", "-std=c++17", "-x", "c++"], ["gcc", "-std=c99", "-m32"]])
def test_the_header_builds_as_cpp_and_32_bit(tmp_path: Path, compiler: list[str]) -> None:
    require_tool(compiler[0], GXX_FIX if compiler[0] == "g++" else "apt install gcc")
    if "-m32" in compiler:
        require_m32()
    (tmp_path / "omni_table.h").write_text(small_header())
    flags = [f for f in CFLAGS if f != "-std=c99"]
    proc = subprocess.run([*compiler, *flags, "-I", str(tmp_path), str(C_DIR / "test_table.c"),
                           str(C_DIR / "test_table_unused.c"), "-o", str(tmp_path / "exe")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    run = subprocess.run([str(tmp_path / "exe")], capture_output=True, text=True, timeout=30)
    assert run.returncode == 0 and "check=0xcbf43926" in run.stdout


# --------------------------------------------------------------------------- C reader of the blob


def corrupt(blob: bytes, offset: int, value: bytes) -> bytes:
    return blob[:offset] + value + blob[offset + len(value):]


@needs_gcc
def test_the_c_blob_reader_accepts_ours_and_refuses_corrupted_ones(tmp_path: Path) -> None:
    payload = np.random.default_rng(11).integers(-32768, 32768, (300, 3)).astype(np.int16)
    blob = table_bin(payload, rate_hz=333.5, scale_radps_per_lsb=0.002)
    exe = build(tmp_path, ["test_table_bin.c"], "bin")

    def read(data: bytes) -> str:
        path = tmp_path / "t.bin"
        path.write_bytes(data)
        proc = subprocess.run([str(exe), str(path)], capture_output=True, text=True, timeout=30)
        assert proc.returncode in (0, 1), proc.stderr
        return proc.stdout.strip()

    scale_bits = int.from_bytes(np.float32(0.002).tobytes(), "little")
    assert read(blob) == (f"ok 1 3 300 333500 0x{scale_bits:08x} 0x{payload_crc32(payload):08x} "
                          f"{int(payload.astype(np.int64).sum())} {payload[0, 0]} {payload[-1, -1]}")
    nan, neg = np.float32("nan").tobytes(), np.float32(-0.002).tobytes()
    cases = {
        "short": blob[:23], "magic": corrupt(blob, 0, b"OMNX"),
        "version": corrupt(blob, 4, (2).to_bytes(2, "little")),
        "wheels": corrupt(blob, 6, (0).to_bytes(2, "little")),
        "rows": corrupt(blob, 8, (0).to_bytes(4, "little")),
        "rate": corrupt(blob, 12, (0).to_bytes(4, "little")),
        "scale": corrupt(blob, 16, nan), "size": blob[:-1],
        "crc": corrupt(blob, 100, bytes([blob[100] ^ 0x01])),
    }
    for name, data in cases.items():
        assert read(data) == f"error {name}", name
    assert read(corrupt(blob, 16, neg)) == "error scale"
    assert read(blob + b"\0") == "error size"
    assert read(corrupt(blob, 8, (301).to_bytes(4, "little"))) == "error size"
    assert read(corrupt(blob, 20, bytes([blob[20] ^ 0x80]))) == "error crc"


def test_the_header_and_the_blob_reader_build_for_cortex_m4(tmp_path: Path) -> None:
    require_tool("arm-none-eabi-gcc", ARM_GCC_FIX)
    (tmp_path / "omni_table.h").write_text(small_header())
    flags = [*CFLAGS, "-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16",
             "-ffunction-sections", "-I", str(tmp_path), "-I", str(HEADER_DIR)]
    for source in ("test_table_player.c", "test_table_bin.c"):
        obj = tmp_path / (source + ".o")
        proc = subprocess.run(["arm-none-eabi-gcc", *flags, "-c", str(C_DIR / source), "-o", str(obj)],
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        assert obj.stat().st_size > 0
