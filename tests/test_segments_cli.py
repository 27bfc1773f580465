"""``omnistream export --format c-segments | bin-segments`` on real files (subprocess CLI): what it
writes, what it says, and bad input (one line, exit 2, nothing left behind)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from firmware_protocol.segments import Piece, evaluate
from streamer.table import SetpointTable

from .helpers import EXAMPLES, assert_bad_input, run_cli
from .segbinreader import read_segments_blob
from .test_table_cli import corrupt_copy


@pytest.fixture(scope="module")
def table3_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("segtables") / "table3.npz"
    proc = run_cli("plan", EXAMPLES / "table3.toml", "-o", path)
    assert proc.returncode == 0, proc.stderr
    return path


def leftovers(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.iterdir() if "omnistream-tmp" in p.name)


def test_bin_segments_of_the_case_study(table3_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "t3.bin"
    proc = run_cli("export", table3_file, "--format", "bin-segments", "-o", out)
    assert proc.returncode == 0, proc.stderr
    table = SetpointTable.load(table3_file)
    blob = read_segments_blob(out.read_bytes())
    assert (blob.wheels, blob.rows, blob.rate_mhz, blob.table_crc32) == (3, table.rows, 1_000_000, table.crc32)
    body_bytes = out.stat().st_size - 32
    assert table.payload_lsb().nbytes / body_bytes >= 40
    pieces = [[Piece(p.length, p.coeffs, p.shifts) for p in w] for w in blob.pieces]
    values = evaluate(pieces).astype(np.int32)
    assert np.abs(values - table.payload_lsb()).max() <= 1
    assert f"{sum(map(len, pieces))} pieces within 1 LSB, {body_bytes} bytes" in proc.stdout
    assert f"table crc32 0x{table.crc32:08x}" in proc.stdout
    assert leftovers(tmp_path) == []


def test_c_segments_with_a_prefix(table3_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "left.h"
    proc = run_cli("export", table3_file, "--format", "c-segments", "--prefix", "left", "-o", out)
    assert proc.returncode == 0, proc.stderr
    text = out.read_text()
    assert "extern const uint32_t left_segments[LEFT_SEGMENTS_WORDS];" in text
    assert "Table: " in text and "table3.toml" in text  # provenance in the top comment
    assert "#define LEFT_SEGMENTS_LAST_ROW_ZERO 1" in text  # the table ends at rest, so do the pieces


def test_a_moving_end_is_warned_about_as_for_rows(tmp_path: Path) -> None:
    from .tablemaker import circle_table, robot
    path = tmp_path / "circle.npz"
    circle_table(robot_config=robot("")).save(path)
    proc = run_cli("export", path, "--format", "bin-segments", "-o", tmp_path / "c.bin")
    assert proc.returncode == 0, proc.stderr
    assert "the last row is not zero" in proc.stderr


@pytest.mark.parametrize("fmt", ["c-segments", "bin-segments"])
def test_a_corrupted_table_is_refused_and_nothing_written(table3_file: Path, tmp_path: Path, fmt: str) -> None:
    bad = corrupt_copy(table3_file, tmp_path / "bad.npz")
    out = tmp_path / ("out.h" if fmt == "c-segments" else "out.bin")
    assert_bad_input(run_cli("export", bad, "--format", fmt, "-o", out), "bad.npz", "meta.crc32")
    assert not out.exists() and leftovers(tmp_path) == []


@pytest.mark.parametrize("args,needles", [
    (("--format", "c-segments", "--prefix", "9lives", "-o", "{d}/o.h"), ("--prefix", "9lives")),
    (("--format", "bin-segments", "-o", "{t}"), ("{t}",)),
    (("--format", "bin-segments", "-o", "{d}/no/o.bin"), ("{d}/no/o.bin",)),
    (("--format", "c-segments", "-o", "{d}"), ("{d}",)),
])
def test_bad_outputs_and_options(table3_file: Path, tmp_path: Path, args: tuple[str, ...],
                                 needles: tuple[str, ...]) -> None:
    before = table3_file.read_bytes()
    fill = {"d": str(tmp_path), "t": str(table3_file)}
    argv = [a.format(**fill) for a in args]
    assert_bad_input(run_cli("export", table3_file, *argv), *(n.format(**fill) for n in needles))
    assert table3_file.read_bytes() == before and sorted(os.listdir(tmp_path)) == []
