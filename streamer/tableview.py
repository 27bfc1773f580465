"""What the streaming side reads from a setpoint table, as a :class:`typing.Protocol`.

Protocol adapters, the session, the loop's safe stop and the simulated base only
index a finished table; they need these attributes and nothing else, so they are
typed against :class:`StreamTable` rather than :class:`streamer.table.SetpointTable`
(which satisfies it, as does any test double with the same attributes).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from .mission import RobotConfig, StreamConfig


class StreamTable(Protocol):
    """A finished table as the real-time layer reads it (SI units, row k at t = k / rate_hz)."""

    @property
    def rate_hz(self) -> float: ...

    @property
    def period_s(self) -> float: ...

    @property
    def rows(self) -> int: ...

    @property
    def n_wheels(self) -> int: ...

    @property
    def robot(self) -> RobotConfig: ...

    @property
    def stream(self) -> StreamConfig: ...

    @property
    def source(self) -> str: ...

    @property
    def scale_radps_per_lsb(self) -> float: ...

    @property
    def t_s(self) -> np.ndarray: ...

    @property
    def x_m(self) -> np.ndarray: ...

    @property
    def y_m(self) -> np.ndarray: ...

    @property
    def theta_rad(self) -> np.ndarray: ...

    @property
    def wheel_radps(self) -> np.ndarray: ...

    def payload_lsb(self) -> np.ndarray:
        """Controller units (rows, n_wheels) int16: what goes on the wire."""
        ...
