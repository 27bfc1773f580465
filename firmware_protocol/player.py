"""Ramp and playback primitives, the Python twin of ``c/omni_player.h``.

The receiver state machine and the table/ring player are built on these: an output never moves by
more than ``step`` LSB per firmware tick.  Integers in, integers out (no float), so the C and the
Python side agree bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence


def step_toward(out: int, target: int, step: int) -> int:
    """``out`` moved towards ``target`` by at most ``step`` LSB."""
    if target - out > step:
        return out + step
    if out - target > step:
        return out - step
    return target


def ramp_vec(out: Sequence[int], target: Sequence[int], step: int) -> tuple[tuple[int, ...], bool]:
    """Every output moved towards its target by at most ``step``; also whether all reached it."""
    moved = tuple(step_toward(o, t, step) for o, t in zip(out, target))
    return moved, moved == tuple(target)


def within_step(out: Sequence[int], target: Sequence[int], step: int) -> bool:
    """Whether every target is within ``step`` of its output (applicable without a ramp)."""
    return all(abs(t - o) <= step for o, t in zip(out, target))


def player_row(tick: int, rows: int) -> int:
    """The table row to play at firmware tick ``tick`` (0 = first row), clamped to the last row."""
    if rows <= 0:
        return 0
    return min(tick, rows - 1)
