"""Table dumps (SPEC section 5): C header compiled by gcc, binary blob read back independently."""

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
from firmware_protocol.dumps import DumpError, c_header, payload_crc32, table_bin

from .binreader import read_blob

C_DIR = Path(__file__).parent / "c"
GOLDEN = Path(__file__).parent / "golden" / "omni_table_small.h"
SMALL = np.array([[0, 1, -1], [32767, -32768, 100], [-5, 6, 7], [8, -9, 10]], dtype=np.int16)
GCC = shutil.which("gcc")
needs_gcc = pytest.mark.skipif(GCC is None, reason="gcc not installed")


def small_header() -> str:
    return c_header(SMALL, rate_hz=1000, scale_radps_per_lsb=0.01, comments=["golden test table"])


def test_c_header_matches_the_golden_file() -> None:
    # regenerate: OMNISTREAM_REGEN_GOLDEN=1 python3 -m pytest tests/test_dumps.py -k golden
    if os.environ.get("OMNISTREAM_REGEN_GOLDEN"):
        GOLDEN.write_text(small_header())
    assert small_header() == GOLDEN.read_text()


def build_and_run(header: str, tmp_path: Path) -> subprocess.CompletedProcess:
    (tmp_path / "omni_table.h").write_text(header)
    exe = tmp_path / "test_table"
    subprocess.run([GCC, "-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-I", str(tmp_path),
                    str(C_DIR / "test_table.c"), str(C_DIR / "test_table_unused.c"), "-o", str(exe)],
                   check=True, capture_output=True, text=True)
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
    proc = build_and_run(c_header(payload, rate_hz=rate_hz, scale_radps_per_lsb=scale), tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == summary(payload, round(rate_hz * 1000), scale)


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
                 f"#define OMNI_PROTOCOL_VERSION {PROTOCOL_VERSION}",
                 "static const int16_t omni_table[OMNI_TABLE_ROWS][OMNI_TABLE_WHEELS]"):
        assert line in text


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
    payload = args.pop("payload_lsb")
    with pytest.raises(DumpError, match=match):
        writer(payload, **args)
