"""The setpoint table: a frozen value object, saved and loaded as a file.

A :class:`SetpointTable` is the sampled trajectory plus the wheel speeds from
inverse kinematics, one row per tick at ``rate_hz``.  Its payload is what the
streamer sends and the firmware embeds: int16 controller units
``round(wheel_radps * gear_ratio * direction / scale)``, checked at
construction so that a value outside int16 is an error and never a wrap.
:mod:`streamer.tablefile` reads and writes the file and checks its meta;
:func:`streamer.tablebuild.build_table` plans a mission into a table.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from firmware_protocol import INT16_MAX, INT16_MIN
from firmware_protocol.dumps import payload_crc32

from . import __version__
from .errors import PlanningError, TableError
from .kinematics import Kinematics, controller_radps
from .mission import RobotConfig, StreamConfig
from .tableconfig import check_robot, check_segments, check_stream
from .tablefile import (FIX_REGENERATE, TABLE_FORMAT, TABLE_FORMAT_VERSION, check_format,
                        check_shapes, check_time, config_from_json, config_to_json, hex_or_repr,
                        meta_list, meta_number, meta_string, read_npz, stream_from_json,
                        write_npz)

# file array name -> SetpointTable attribute (the file's array names)
STATE_ARRAYS = {"t": "t_s", "x": "x_m", "y": "y_m", "theta": "theta_rad", "vx": "vx_mps",
                "vy": "vy_mps", "omega": "omega_radps", "vx_body": "vx_body_mps",
                "vy_body": "vy_body_mps"}
# the sampled columns a table keeps (t_s and segment come with every sample)
TABLE_COLUMNS = tuple(attr for attr in STATE_ARRAYS.values() if attr != "t_s")


_UNSEGMENTED = np.zeros(0, dtype=np.int32)  # the default of SetpointTable.segment: "not given"


@dataclass(frozen=True)
class SegmentInfo:
    """What a table remembers of each planned segment (for info and plots)."""

    index: int
    t0_s: float
    duration_s: float
    length_m: float
    control_points_m: tuple[tuple[float, float], ...]
    time_scale: float = 1.0  # duration / duration as planned before --scale-time


@dataclass(frozen=True, eq=False)
class SetpointTable:
    """Fixed-rate table of states and wheel speeds; row k is the state at t = k / rate_hz.

    State arrays are (rows,) float64 in SI (world-frame velocities, plus the
    body-frame ones the kinematics used); ``wheel_radps`` is (rows, n_wheels)
    at the wheel, before ``directions`` and ``gear_ratio``.  ``segment`` is
    each row's segment index.  Arrays are stored read-only.

    Raises ValueError on inconsistent shapes and :class:`PlanningError` when
    the payload does not fit int16 at ``scale_radps_per_lsb``.
    """

    rate_hz: float
    robot: RobotConfig
    mission_sha256: str
    scale_radps_per_lsb: float
    t_s: np.ndarray
    x_m: np.ndarray
    y_m: np.ndarray
    theta_rad: np.ndarray
    vx_mps: np.ndarray
    vy_mps: np.ndarray
    omega_radps: np.ndarray
    vx_body_mps: np.ndarray
    vy_body_mps: np.ndarray
    wheel_radps: np.ndarray
    segment: np.ndarray = field(default_factory=lambda: _UNSEGMENTED)  # default: all segment 0
    segments: tuple[SegmentInfo, ...] = ()
    stream: StreamConfig = StreamConfig()
    source: str = ""
    _payload: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"rate_hz must be > 0, not {self.rate_hz}")
        if not (math.isfinite(self.scale_radps_per_lsb) and self.scale_radps_per_lsb > 0):
            raise ValueError(f"scale_radps_per_lsb must be > 0, not {self.scale_radps_per_lsb}")
        rows = len(np.asarray(self.t_s))
        for attr in STATE_ARRAYS.values():
            self._freeze(attr, np.float64, (rows,))
        self._freeze("wheel_radps", np.float64, (rows, self.robot.n_wheels))
        if self.segment is _UNSEGMENTED:
            object.__setattr__(self, "segment", np.zeros(rows, dtype=np.int32))
        self._freeze("segment", np.int32, (rows,))
        if rows < 1:
            raise ValueError("a table needs at least one row")
        if len(self.robot.directions) != self.robot.n_wheels:
            raise ValueError(f"robot.directions has {len(self.robot.directions)} items for "
                             f"{self.robot.n_wheels} wheels")
        object.__setattr__(self, "_payload", self._compute_payload())

    def _freeze(self, attr: str, dtype: type, shape: tuple[int, ...]) -> None:
        array = getattr(self, attr)
        if not _frozen_owned(array, dtype):  # a frozen array that owns its data is kept, not copied
            array = np.array(array, dtype=dtype)
        if array.shape != shape:
            raise ValueError(f"{attr} has shape {array.shape}, expected {shape}")
        if dtype is np.float64 and array.size and not _finite_bounds(array):
            raise ValueError(f"{attr} has non-finite values")
        array.setflags(write=False)
        object.__setattr__(self, attr, array)

    def _compute_payload(self) -> np.ndarray:
        lsb = controller_radps(self.wheel_radps, self.robot)
        lsb /= self.scale_radps_per_lsb
        np.rint(lsb, out=lsb)
        if lsb.size and (lsb.max() > INT16_MAX or lsb.min() < INT16_MIN):
            raise self._overflow(lsb)
        payload = lsb.astype(np.int16)
        payload.setflags(write=False)
        return payload

    def _overflow(self, lsb: np.ndarray) -> PlanningError:
        row, wheel = np.unravel_index(int(np.argmax(np.abs(lsb))), lsb.shape)
        motor = float(np.max(np.abs(lsb))) * self.scale_radps_per_lsb
        fit = _round_up(motor / INT16_MAX)
        return PlanningError(
            f"wheel w{wheel} needs {lsb[row, wheel]:.6g} LSB at t = {self.t_s[row]:.3f} s "
            f"({motor:.6g} rad/s at the motor), outside int16 at scale "
            f"{self.scale_radps_per_lsb:g} rad/s per LSB", source=self.source or None,
            field="stream.scale", fix=f"set [stream] scale = {fit:g} (or larger), or lower the speeds")

    # ------------------------------------------------------------------ derived values

    @property
    def rows(self) -> int:
        return int(self.t_s.shape[0])

    @property
    def n_wheels(self) -> int:
        return int(self.wheel_radps.shape[1])

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def duration_s(self) -> float:
        """Time of the last row, (rows - 1) / rate_hz, in s (>= the planned duration)."""
        return (self.rows - 1) / self.rate_hz

    @property
    def planned_duration_s(self) -> float:
        """The trajectory's duration T in s (the last row's time if no segments are known)."""
        if not self.segments:
            return self.duration_s
        return self.segments[-1].t0_s + self.segments[-1].duration_s

    @property
    def kinematics(self) -> Kinematics:
        return Kinematics.from_robot(self.robot)

    def payload_lsb(self) -> np.ndarray:
        """Controller units (rows, n_wheels) int16, read-only: what goes on the wire."""
        return self._payload

    @property
    def crc32(self) -> int:
        """CRC-32 (zlib/IEEE) of the payload as int16 little-endian, row-major."""
        return payload_crc32(self._payload)

    @property
    def meta(self) -> dict[str, Any]:
        """The JSON-able description stored as ``meta`` in the file."""
        return {
            "format": TABLE_FORMAT, "format_version": TABLE_FORMAT_VERSION,
            "created_by": f"omnistream {__version__}", "rate_hz": self.rate_hz,
            "rows": self.rows, "n_wheels": self.n_wheels,
            "duration_s": self.planned_duration_s, "last_row_t_s": self.duration_s,
            "robot": config_to_json(self.robot), "stream": config_to_json(self.stream),
            "mission_sha256": self.mission_sha256, "source": self.source,
            "scale_radps_per_lsb": self.scale_radps_per_lsb, "crc32": self.crc32,
            "payload": "int16 little-endian row-major, "
                       "round(wheel_radps * gear_ratio * direction / scale_radps_per_lsb)",
            "segments": [config_to_json(s) for s in self.segments],
        }

    # ------------------------------------------------------------------ files

    def save(self, path: str | Path) -> None:
        """Write the table to ``path`` (.npz) atomically; raises InputError if unwritable."""
        arrays = {name: getattr(self, attr) for name, attr in STATE_ARRAYS.items()}
        arrays["wheel"] = self.wheel_radps
        arrays["segment"] = self.segment
        write_npz(path, arrays, self.meta)

    @classmethod
    def load(cls, path: str | Path) -> "SetpointTable":
        """Read a table written by :meth:`save`, never unpickling.

        Raises :class:`TableError` (naming the file and field) for a missing or
        mistyped array, an unknown format version, a shape that does not match
        the meta, or a CRC-32 that does not match the payload.
        """
        source = str(path)
        expected = {name: ("f", 1) for name in STATE_ARRAYS}
        expected.update(wheel=("f", 2), segment=("i", 1))
        arrays, meta = read_npz(path, expected)
        check_format(meta, source)
        robot = config_from_json(RobotConfig, meta.get("robot"), source=source, field="robot")
        stream = stream_from_json(meta.get("stream"), source=source)
        segments = tuple(config_from_json(SegmentInfo, s, source=source, field=f"segments[{i}]")
                         for i, s in enumerate(meta_list(meta, "segments", source)))
        check_robot(robot, source)
        check_stream(stream, source)
        check_segments(segments, source)
        check_shapes(arrays, meta, robot, source)
        try:
            table = cls(rate_hz=meta_number(meta, "rate_hz", source), robot=robot,
                        mission_sha256=meta_string(meta, "mission_sha256", source),
                        scale_radps_per_lsb=meta_number(meta, "scale_radps_per_lsb", source),
                        **{attr: arrays[name] for name, attr in STATE_ARRAYS.items()},
                        wheel_radps=arrays["wheel"], segment=arrays["segment"],
                        segments=segments, stream=stream, source=meta_string(meta, "source", source))
        except (ValueError, PlanningError) as err:
            raise TableError(f"is inconsistent: {err}", source=source, fix=FIX_REGENERATE) from err
        check_time(table.t_s, table.rate_hz, source)
        if table.crc32 != meta.get("crc32"):
            raise TableError(f"CRC-32 of the payload is 0x{table.crc32:08x}, meta says "
                             f"{hex_or_repr(meta.get('crc32'))}: the file is corrupt or was edited",
                             source=source, field="meta.crc32", fix=FIX_REGENERATE)
        return table


def _frozen_owned(array: Any, dtype: type) -> bool:
    """True for a read-only C-contiguous ``dtype`` ndarray that owns its data (what
    ``build_table`` hands over): nobody can write to it, so the table needs no copy."""
    return (isinstance(array, np.ndarray) and array.dtype == dtype and array.flags.owndata
            and not array.flags.writeable and array.flags.c_contiguous)


def _finite_bounds(array: np.ndarray) -> bool:
    """All values finite: min and max propagate NaN, so two reductions, no boolean array."""
    return bool(np.isfinite(array.min()) and np.isfinite(array.max()))


def _round_up(value: float) -> float:
    """A tidy number >= value (1, 2 or 5 times a power of ten)."""
    exponent = math.floor(math.log10(value))
    for step in (1.0, 2.0, 5.0, 10.0):
        if step * 10.0 ** exponent >= value:
            return step * 10.0 ** exponent
    return value  # pragma: no cover
