"""The speed law of a segment: what a planned segment holds, whichever law planned it.

A law gives the arc length travelled, the speed and the acceleration along the path at local
times (0 at the segment start, ``duration_s`` at its end), and says in one line what it is
(``plan`` prints it, errors quote it).  Two laws implement it: the paper's sinusoidal
acceleration (``velocity.SpeedProfile``, Eq. 13-24) and the time-optimal law under the wheel
limits (``fastest.FastestSpeed``).  A new law is one more class with these members and one
more name in ``mission.SPEED_LAWS``.
"""

from __future__ import annotations

from typing import Protocol

import numpy as np


class SpeedLaw(Protocol):
    """Distance, speed and acceleration along the path at local times t in [0, duration_s]."""

    @property
    def name(self) -> str:
        """The ``[path] speed`` value that selects this law."""
        ...

    @property
    def length_m(self) -> float: ...

    @property
    def duration_s(self) -> float: ...

    @property
    def v_s_mps(self) -> float:
        """Speed at the segment start."""
        ...

    @property
    def v_g_mps(self) -> float:
        """Speed at the segment end."""
        ...

    def distance_m(self, t_s: np.ndarray) -> np.ndarray: ...

    def speed_mps(self, t_s: np.ndarray) -> np.ndarray: ...

    def accel_mps2(self, t_s: np.ndarray) -> np.ndarray: ...

    def distance_and_speed(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(s in m, v in m/s) at once: what a table needs."""
        ...

    def describe(self) -> str:
        """One line for people: the law and its numbers (SI)."""
        ...
