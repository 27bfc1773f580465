"""Controller units of a measured speed -> rad/s at the wheel, per wheel.

Every controller reports the motor's speed in its own unit; the table (and every
figure of the report) is in rad/s at the wheel.  The motor turns ``gear_ratio`` times
faster than the wheel, in the sense ``directions[i]`` (+1/-1) of wheel i, as the
commands were converted (``streamer.kinematics.controller_radps``), so:

    wheel rad/s = value x (motor rad/s per unit) / (gear_ratio x directions[i])

with motor rad/s per unit: native LSB ``scale`` (rad/s per LSB), ODrive turns/s 2 pi,
VESC ERPM 2 pi / (60 x pole pairs), CiA 402 0x606C rpm 2 pi / 60 or counts/s
2 pi / counts_per_rev.  The factors are computed once; a reader multiplies.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

TWO_PI = 2.0 * math.pi


@dataclass(frozen=True)
class WheelConversion:
    """``radps_per_unit[i]``: rad/s at wheel i per controller unit ``unit``."""

    unit: str
    radps_per_unit: tuple[float, ...]

    @classmethod
    def at_motor(cls, unit: str, motor_radps_per_unit: float, gear_ratio: float,
                 directions: Sequence[int]) -> "WheelConversion":
        """From the motor-side factor, the gear ratio and the wheels' directions.

        Raises ValueError for a zero factor, gear ratio or direction.
        """
        if not motor_radps_per_unit or not gear_ratio or not all(directions):
            raise ValueError(f"{unit}: the unit factor, the gear ratio and every direction "
                             "must be non-zero")
        return cls(unit, tuple(motor_radps_per_unit / (gear_ratio * d) for d in directions))

    @property
    def n_wheels(self) -> int:
        return len(self.radps_per_unit)

    def wheel_radps(self, wheel: int, value: float) -> float:
        """rad/s at ``wheel`` for one value in controller units."""
        return value * self.radps_per_unit[wheel]

    def bank_radps(self, first_wheel: int, values: Sequence[float]) -> tuple[float, ...]:
        """rad/s at wheels ``first_wheel ..`` for consecutive values (extra values dropped)."""
        factors = self.radps_per_unit[first_wheel:first_wheel + len(values)]
        return tuple(v * f for v, f in zip(values, factors))


def native_conversion(scale_radps_per_lsb: float, gear_ratio: float,
                      directions: Sequence[int]) -> WheelConversion:
    """Native FEEDBACK: int16 LSB at the motor, ``scale`` rad/s per LSB (as the setpoints)."""
    return WheelConversion.at_motor("LSB", scale_radps_per_lsb, gear_ratio, directions)


def odrive_conversion(gear_ratio: float, directions: Sequence[int]) -> WheelConversion:
    """ODrive Get_Encoder_Estimates Vel_Estimate: turns/s at the motor."""
    return WheelConversion.at_motor("turns/s", TWO_PI, gear_ratio, directions)


def vesc_conversion(pole_pairs: int, gear_ratio: float,
                    directions: Sequence[int]) -> WheelConversion:
    """VESC CAN_PACKET_STATUS: electrical rpm = motor rpm x pole pairs.  Raises ValueError
    for pole_pairs < 1."""
    if pole_pairs < 1:
        raise ValueError(f"pole_pairs must be >= 1, not {pole_pairs}")
    return WheelConversion.at_motor("ERPM", TWO_PI / (60.0 * pole_pairs), gear_ratio, directions)


def cia402_conversion(velocity_unit: str, counts_per_rev: int, gear_ratio: float,
                      directions: Sequence[int]) -> WheelConversion:
    """CiA 402 0x606C velocity actual value, in the drive's unit of 0x60FF: ``"rpm"`` or
    ``"counts_per_s"`` (``counts_per_rev`` counts per motor revolution).  Raises ValueError
    for another unit or counts_per_rev < 1."""
    if velocity_unit == "rpm":
        return WheelConversion.at_motor("rpm", TWO_PI / 60.0, gear_ratio, directions)
    if velocity_unit == "counts_per_s":
        if counts_per_rev < 1:
            raise ValueError(f"counts_per_rev must be >= 1, not {counts_per_rev}")
        return WheelConversion.at_motor("counts/s", TWO_PI / counts_per_rev, gear_ratio,
                                        directions)
    raise ValueError(f"velocity_unit must be 'rpm' or 'counts_per_s', not {velocity_unit!r}")
