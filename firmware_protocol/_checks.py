"""Range checks shared by the encoders; each raises ``EncodeError`` naming the value."""

from __future__ import annotations

from collections.abc import Sequence
from numbers import Integral

import numpy as np

from .definition import INT16_MAX, INT16_MIN, MAX_BASE_ID, MAX_WHEELS
from .errors import EncodeError


def check_int(name: str, value: object, low: int, high: int) -> int:
    """``value`` as an int in [low, high], else ``EncodeError``."""
    if isinstance(value, bool) or not isinstance(value, Integral):
        raise EncodeError(f"{name} must be an integer, got {value!r}")
    if not low <= int(value) <= high:
        raise EncodeError(f"{name} = {value} is outside {low}..{high}")
    return int(value)


def check_seq(seq: object) -> int:
    """A tick counter: any non-negative int, sent mod 65536."""
    return check_int("seq", seq, 0, (1 << 63) - 1) & 0xFFFF


def check_base_id(base_id: object) -> int:
    """An 11-bit base id leaving room for the protocol's id block."""
    return check_int("base_id", base_id, 0, MAX_BASE_ID)


def check_wheels(wheel_lsb: Sequence[int]) -> tuple[int, ...]:
    """1..8 int16 wheel setpoints as a tuple of ints."""
    values = tuple(check_int(f"wheel_lsb[{i}]", v, INT16_MIN, INT16_MAX) for i, v in enumerate(wheel_lsb))
    if not 1 <= len(values) <= MAX_WHEELS:
        raise EncodeError(f"{len(values)} wheels; the protocol carries 1..{MAX_WHEELS}")
    return values


def check_wheel_table(wheel_lsb: np.ndarray) -> np.ndarray:
    """A (rows, n) integer table fitting int16, returned as little-endian int16."""
    table = np.asarray(wheel_lsb)
    if table.ndim != 2 or not 1 <= table.shape[1] <= MAX_WHEELS:
        raise EncodeError(f"wheel table shape {table.shape}; expected (rows, 1..{MAX_WHEELS})")
    if not np.issubdtype(table.dtype, np.integer):
        raise EncodeError(f"wheel table dtype {table.dtype}; expected integers (controller LSB)")
    if table.size and (table.min() < INT16_MIN or table.max() > INT16_MAX):
        raise EncodeError(f"wheel table values {table.min()}..{table.max()} do not fit int16")
    return table.astype("<i2")


def check_flags_column(flags: np.ndarray | int, rows: int) -> np.ndarray:
    """Per-row u8 flags (a scalar is broadcast)."""
    column = np.broadcast_to(np.asarray(flags), (rows,))
    if not np.issubdtype(column.dtype, np.integer):
        raise EncodeError(f"flags dtype {column.dtype}; expected integers")
    if rows and (column.min() < 0 or column.max() > 0xFF):
        raise EncodeError("flags do not fit u8")
    return column.astype(np.uint8)
