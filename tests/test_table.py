"""SetpointTable: payload, CRC, int16 limits, .npz round trip and refusals."""

from __future__ import annotations

import dataclasses
import json
import zlib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from streamer.errors import InputError, PlanningError, TableError
from streamer.table import SetpointTable
from streamer.tablefile import TABLE_FORMAT_VERSION

from .tablemaker import circle_table, robot


def test_payload_is_rounded_controller_units() -> None:
    geared = robot("gear_ratio = 3.5\ndirections = [1, -1, 1]")
    table = circle_table(robot_config=geared, scale=0.05)
    expected = np.rint(table.wheel_radps * 3.5 * np.array([1, -1, 1]) / 0.05)
    payload = table.payload_lsb()
    assert payload.dtype == np.int16 and payload.shape == (table.rows, 3)
    np.testing.assert_array_equal(payload, expected)
    assert not payload.flags.writeable


def test_crc32_is_zlib_over_little_endian_row_major() -> None:
    table = circle_table()
    payload = table.payload_lsb()
    manual = b"".join(int(v).to_bytes(2, "little", signed=True) for v in payload.ravel())
    assert table.crc32 == zlib.crc32(manual)
    assert table.meta["crc32"] == table.crc32


def test_value_object_is_frozen() -> None:
    table = circle_table()
    with pytest.raises(dataclasses.FrozenInstanceError):
        table.rate_hz = 5.0  # type: ignore[misc]
    with pytest.raises(ValueError):
        table.wheel_radps[0, 0] = 1.0
    assert (table.rows, table.n_wheels, table.period_s) == (201, 3, 0.01)
    assert table.duration_s == pytest.approx(2.0)


def one_value_table(lsb: float) -> SetpointTable:
    """A one-row table whose wheel 1 needs ``lsb`` LSB at scale 0.01 (gear 1)."""
    table = circle_table(rows=1)
    wheel = np.zeros((1, 3))
    wheel[0, 1] = lsb * 0.01
    return dataclasses.replace(table, wheel_radps=wheel)


@pytest.mark.parametrize("lsb", [32767.0, -32768.0, 32767.4, -32768.4])
def test_int16_extremes_fit(lsb: float) -> None:
    assert one_value_table(lsb).payload_lsb()[0, 1] == round(lsb)


@pytest.mark.parametrize("lsb", [32767.6, -32768.6, 40000.0, -1e6])
def test_outside_int16_is_a_planning_error_not_a_wrap(lsb: float) -> None:
    with pytest.raises(PlanningError) as info:
        one_value_table(lsb)
    message = str(info.value)
    assert "wheel w1" in message and "t = 0.000 s" in message and "[stream] scale" in message


@settings(max_examples=60, deadline=None)
@given(lsb=st.floats(-40000, 40000))
def test_payload_never_wraps(lsb: float) -> None:
    try:
        value = int(one_value_table(lsb).payload_lsb()[0, 1])
    except PlanningError:
        assert abs(round(lsb)) > 32767 and round(lsb) != -32768
    else:
        assert abs(value - lsb) <= 0.5


def test_save_load_round_trip(tmp_path: Path) -> None:
    table = circle_table(robot_config=robot("gear_ratio = 2\ndirections = [-1, 1, 1]"))
    path = tmp_path / "t.npz"
    table.save(path)
    back = SetpointTable.load(path)
    assert back.robot == table.robot and back.stream == table.stream
    assert (back.rate_hz, back.mission_sha256, back.scale_radps_per_lsb, back.source) == \
           (table.rate_hz, table.mission_sha256, table.scale_radps_per_lsb, table.source)
    for attr in ("t_s", "x_m", "y_m", "theta_rad", "vx_mps", "vy_mps", "omega_radps",
                 "vx_body_mps", "vy_body_mps", "wheel_radps", "segment"):
        np.testing.assert_array_equal(getattr(back, attr), getattr(table, attr))
    np.testing.assert_array_equal(back.payload_lsb(), table.payload_lsb())
    assert back.meta == table.meta
    assert back.meta["format_version"] == TABLE_FORMAT_VERSION


def test_save_is_atomic(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="cannot be written"):
        circle_table().save(tmp_path / "missing-dir" / "t.npz")
    assert not (tmp_path / "missing-dir").exists()
    assert list(tmp_path.iterdir()) == []


def rewrite(src: Path, dst: Path, **changes: object) -> Path:
    """Copy the arrays of ``src`` to ``dst`` with some replaced (None = drop)."""
    with np.load(src, allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in npz.files}
    for name, value in changes.items():
        if value is None:
            del arrays[name]
        else:
            arrays[name] = value
    np.savez(dst, **arrays)
    return dst


def edited_meta(src: Path, **updates: object) -> np.ndarray:
    with np.load(src, allow_pickle=False) as npz:
        meta = json.loads(str(npz["meta"]))
    meta.update(updates)
    return np.array(json.dumps(meta))


@pytest.fixture
def good(tmp_path: Path) -> Path:
    path = tmp_path / "good.npz"
    circle_table().save(path)
    return path


def corrupt_wheel(src: Path) -> np.ndarray:
    with np.load(src) as npz:
        wheel = npz["wheel"].copy()
    wheel[17, 2] += 0.5
    return wheel


CORRUPTIONS = {
    "crc": (lambda src: {"wheel": corrupt_wheel(src)}, "meta.crc32"),
    "version": (lambda src: {"meta": edited_meta(src, format_version=99)}, "meta.format_version"),
    "missing": (lambda src: {"vy_body": None}, "vy_body"),
    "dtype": (lambda src: {"wheel": np.load(src)["wheel"].astype(np.float32)}, "wheel"),
    "columns": (lambda src: {"wheel": np.zeros((201, 4))}, "wheel"),
    "rows": (lambda src: {"x": np.zeros(200)}, "x"),
    "object": (lambda src: {"t": np.array([object()] * 201)}, "t"),
    "meta_json": (lambda src: {"meta": np.array("{not json")}, "meta"),
    "rate": (lambda src: {"meta": edited_meta(src, rate_hz=50.0)}, "t"),
    "gear": (lambda src: {"meta": edited_meta(src, robot={
        **json.loads(str(np.load(src)["meta"]))["robot"], "gear_ratio": 2.0})}, "meta.crc32"),
    "robot_field": (lambda src: {"meta": edited_meta(src, robot={"kind": "omni3"})}, "meta.robot."),
}


@pytest.mark.parametrize("name", sorted(CORRUPTIONS))
def test_load_refuses_a_bad_table(good: Path, tmp_path: Path, name: str) -> None:
    make, field = CORRUPTIONS[name]
    bad = rewrite(good, tmp_path / "bad.npz", **make(good))
    with pytest.raises(TableError) as info:
        SetpointTable.load(bad)
    assert str(bad) in str(info.value) and field in str(info.value)


@pytest.mark.parametrize("content", [b"", b"PK\x03\x04 truncated", b"hello"])
def test_load_refuses_a_file_that_is_not_a_table(tmp_path: Path, content: bytes) -> None:
    path = tmp_path / "junk.npz"
    path.write_bytes(content)
    with pytest.raises(TableError, match="junk.npz"):
        SetpointTable.load(path)


def test_load_refuses_a_bare_npy_array(tmp_path: Path) -> None:
    path = tmp_path / "array.npz"
    with path.open("wb") as fh:
        np.save(fh, np.zeros(3))
    with pytest.raises(TableError, match="array.npz: is a single numpy array"):
        SetpointTable.load(path)


def test_load_of_a_missing_file(tmp_path: Path) -> None:
    with pytest.raises(TableError, match="does not exist"):
        SetpointTable.load(tmp_path / "nope.npz")
