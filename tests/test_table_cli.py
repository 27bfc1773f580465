"""``omnistream export`` and ``omnistream info`` on real table files (subprocess CLI)."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from streamer.table import SetpointTable

from .binreader import read_blob
from .helpers import assert_bad_input, run_cli
from .tablemaker import circle_table, robot


@pytest.fixture(scope="module")
def table_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("tables") / "circle.npz"
    circle_table(robot_config=robot("gear_ratio = 2\ndirections = [1, -1, 1]")).save(path)
    return path


def test_export_csv_matches_spec(table_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "t.csv"
    proc = run_cli("export", table_file, "--format", "csv", "-o", out)
    assert proc.returncode == 0, proc.stderr
    table = SetpointTable.load(table_file)
    lines = out.read_text().splitlines()
    assert lines[0].startswith("# units: t s, x m, y m, theta rad, vx m/s")
    assert "w0..w2 rad/s at the wheel" in lines[0]
    assert lines[1] == "t,x,y,theta,vx,vy,omega,vx_body,vy_body,w0,w1,w2"
    assert len(lines) == 2 + table.rows
    values = np.array([[float(v) for v in line.split(",")] for line in lines[2:]])
    expected = np.column_stack([table.t_s, table.x_m, table.y_m, table.theta_rad, table.vx_mps,
                                table.vy_mps, table.omega_radps, table.vx_body_mps,
                                table.vy_body_mps, table.wheel_radps])
    np.testing.assert_array_equal(values, expected)  # repr-exact: bit-for-bit after parsing
    # wheel columns are rad/s at the wheel: no gear ratio, no direction flip
    np.testing.assert_array_equal(values[:, 9:], table.wheel_radps)


def test_export_csv_in_motor_side_lsb(table_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "lsb.csv"
    proc = run_cli("export", table_file, "--format", "csv", "--units", "lsb", "-o", out)
    assert proc.returncode == 0, proc.stderr
    table = SetpointTable.load(table_file)
    units = out.read_text().splitlines()[0]
    assert "w0..w2 LSB motor side" in units and "gear_ratio 2" in units
    with out.open(newline="") as f:  # a CSV tool's view: skip the comment line, read by name
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    assert list(rows[0]) == ["t", "x", "y", "theta", "vx", "vy", "omega", "vx_body", "vy_body",
                             "w0", "w1", "w2"]
    lsb = np.array([[int(row[f"w{i}"]) for i in range(3)] for row in rows])
    np.testing.assert_array_equal(lsb, table.payload_lsb())  # what goes on the wire
    # independent of the payload code: wheel rad/s x gear 2 x directions (1, -1, 1) / 0.01
    np.testing.assert_allclose(lsb, table.wheel_radps * [2, -2, 2] / 0.01, atol=0.5)
    assert float(rows[1]["t"]) == table.t_s[1]
    assert all(v.lstrip("-").isdigit() for v in out.read_text().splitlines()[5].split(",")[9:])


def test_export_header_with_a_prefix_warns_about_a_moving_last_row(table_file: Path,
                                                                   tmp_path: Path) -> None:
    table = SetpointTable.load(table_file)
    last = table.payload_lsb()[-1]
    assert last.any()  # the circle table ends at speed
    out = tmp_path / "left.h"
    proc = run_cli("export", table_file, "--format", "c-header", "--prefix", "left", "-o", out)
    assert proc.returncode == 0, proc.stderr
    warning = proc.stderr.strip()
    assert warning.startswith("warning: ") and "last row is not zero" in warning
    assert f"w0 = {last[0]}" in warning and len(warning.splitlines()) == 1
    text = out.read_text()
    # accel step: 400 rad/s^2 x gear 2 / 100 Hz / 0.01 rad/s per LSB = 800 LSB per tick
    for line in ("#define LEFT_TABLE_ACCEL_STEP_LSB 800u", "#define LEFT_TABLE_RATE_HZ 100",
                 "#define LEFT_TABLE_MAX_SPEED_LSB 12000u", "#define LEFT_TABLE_LAST_ROW_ZERO 0",
                 f'#define LEFT_TABLE_MISSION_SHA256 "{table.mission_sha256}"',
                 "extern const int16_t left_table[LEFT_TABLE_ROWS][LEFT_TABLE_WHEELS];",
                 "#if defined(LEFT_TABLE_IMPLEMENTATION)"):
        assert line in text
    assert "omni_table[" not in text


def test_export_refuses_a_bad_prefix(table_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "x.h"
    proc = run_cli("export", table_file, "--format", "c-header", "--prefix", "9lives", "-o", out)
    assert proc.returncode == 2 and "--prefix" in proc.stderr and "C identifier" in proc.stderr
    assert "Traceback" not in proc.stderr and not out.exists()


def test_export_bin_and_header(table_file: Path, tmp_path: Path) -> None:
    table = SetpointTable.load(table_file)
    assert run_cli("export", table_file, "--format", "bin", "-o", tmp_path / "t.bin").returncode == 0
    blob = read_blob((tmp_path / "t.bin").read_bytes())
    np.testing.assert_array_equal(blob.payload, table.payload_lsb())
    assert (blob.crc32, blob.rate_mhz) == (table.crc32, 100_000)
    assert run_cli("export", table_file, "--format", "c-header", "-o",
                   tmp_path / "t.h").returncode == 0
    assert f"#define OMNI_TABLE_CRC32 0x{table.crc32:08x}u" in (tmp_path / "t.h").read_text()


def test_info_prints_meta_checksum_and_limits(table_file: Path) -> None:
    proc = run_cli("info", table_file)
    assert proc.returncode == 0, proc.stderr
    table = SetpointTable.load(table_file)
    assert f"0x{table.crc32:08x}" in proc.stdout
    assert "201 rows" in proc.stdout and "omni3" in proc.stdout
    assert "limit 60 rad/s: ok" in proc.stdout and "limit 400 rad/s^2: ok" in proc.stdout
    assert "gear_ratio 2" in proc.stdout and "directions [1, -1, 1]" in proc.stdout


def corrupt_copy(src: Path, dst: Path) -> Path:
    with np.load(src, allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in npz.files}
    arrays["wheel"] = arrays["wheel"].copy()
    arrays["wheel"][3, 1] = 99.0
    np.savez(dst, **arrays)
    return dst


@pytest.mark.parametrize("fmt", ["csv", "c-header", "bin"])
def test_corrupted_table_is_refused(table_file: Path, tmp_path: Path, fmt: str) -> None:
    bad = corrupt_copy(table_file, tmp_path / "bad.npz")
    out = tmp_path / ("out" + {"csv": ".csv", "c-header": ".h", "bin": ".bin"}[fmt])
    proc = run_cli("export", bad, "--format", fmt, "-o", out)
    assert_bad_input(proc, "bad.npz", "meta.crc32", "omnistream plan")
    assert not out.exists()


def test_info_refuses_an_unknown_version(table_file: Path, tmp_path: Path) -> None:
    with np.load(table_file, allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in npz.files}
    meta = json.loads(str(arrays["meta"]))
    arrays["meta"] = np.array(json.dumps(meta | {"format_version": 2}))
    np.savez(tmp_path / "v2.npz", **arrays)
    assert_bad_input(run_cli("info", tmp_path / "v2.npz"), "v2.npz", "meta.format_version")


def test_export_to_an_unwritable_place(table_file: Path, tmp_path: Path) -> None:
    out = tmp_path / "no" / "such" / "dir.csv"
    assert_bad_input(run_cli("export", table_file, "--format", "csv", "-o", out), str(out))
    assert not out.parent.exists()
