"""Test doubles for the scheduler: a fake monotonic clock, a recording transport
(a real ``Transport`` subclass, so the base class's counting and error wrapping
run), and a labelling adapter whose frames say which row/ramp/stop tick they are.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Sequence

import numpy as np

from streamer.mission import RobotConfig, StreamConfig
from streamer.protocols.base import ProtocolAdapter, Tick
from streamer.safestop import StopCause
from streamer.transport.base import Transport


class FakeClock:
    """Monotonic ns clock: each read advances ``read_step_ns``; sleep advances by the request."""

    def __init__(self, start_ns: int = 1_000_000_000, read_step_ns: int = 1_000,
                 oversleep_ns: int = 0) -> None:
        self.now_ns = start_ns
        self.read_step_ns = read_step_ns
        self.oversleep_ns = oversleep_ns
        self.sleeps: list[float] = []

    def clock_ns(self) -> int:
        self.now_ns += self.read_step_ns
        return self.now_ns

    def sleep_s(self, seconds: float) -> None:
        assert seconds >= 0
        self.sleeps.append(seconds)
        self.now_ns += int(seconds * 1e9) + self.oversleep_ns

    def stall(self, ns: int) -> None:
        self.now_ns += ns


@dataclass
class Sent:
    t_ns: int
    frames: tuple


class RecordingTransport(Transport):
    """Records (fake time the frame left, frames) per tick; can delay, stall or fail chosen ticks.

    ``delays[call]`` advances the clock inside the send *before* the frame leaves (the
    process preempted between the loop's clock read and the write, or a write that took
    that long); ``stalls[call]`` advances it *after* the frame left, before the send returns.
    """

    kind = "test"

    def __init__(self, clock: FakeClock, *, stalls: dict[int, int] | None = None,
                 delays: dict[int, int] | None = None,
                 fail_at: set[int] | None = None, fail_always_from: int | None = None) -> None:
        super().__init__(description="recording")
        self.clock = clock
        self.stalls = stalls or {}
        self.delays = delays or {}
        self.fail_at = fail_at or set()
        self.fail_always_from = fail_always_from
        self.sent: list[Sent] = []
        self.calls = 0

    def _open(self) -> None:
        pass

    def _send_tick(self, frames: Sequence[Any]) -> None:
        call, self.calls = self.calls, self.calls + 1
        if call in self.fail_at or (self.fail_always_from is not None
                                    and call >= self.fail_always_from):
            raise OSError(105, "No buffer space available")
        self.clock.stall(self.delays.get(call, 0))
        self.sent.append(Sent(self.clock.now_ns, tuple(frames)))
        self.clock.stall(self.stalls.get(call, 0))

    def _close(self) -> None:
        pass

    def labels(self, kind: str) -> list[tuple]:
        return [s.frames[0] for s in self.sent if s.frames[0][0] == kind]


@dataclass(frozen=True)
class FakeTable:
    wheel_radps: np.ndarray
    rate_hz: float
    robot: RobotConfig = field(default_factory=lambda: RobotConfig(
        kind="omni3", wheel_radius_m=0.05, max_wheel_speed_radps=60.0,
        max_wheel_accel_radps2=400.0, base_radius_m=0.2, wheel_angles_rad=(0.0, 2.1, 4.2),
        directions=(1, 1, 1)))

    scale_radps_per_lsb: float = 0.01

    @property
    def n_wheels(self) -> int:
        return int(self.wheel_radps.shape[1])

    def payload_lsb(self) -> np.ndarray:
        return np.rint(self.wheel_radps / self.scale_radps_per_lsb).astype(np.int16)


class LabelAdapter(ProtocolAdapter):
    """Frames are labels: ("row", k), ("ramp", seq, wheel_radps tuple), ("stop", cause, seq)."""

    name = "label"
    transport_kinds = frozenset({"test"})

    start_len = 0

    def start_ticks(self) -> list[Tick]:
        return [(("start", i),) for i in range(self.start_len)]

    def table_ticks(self) -> list[Tick]:
        return [(("row", k),) for k in range(self.table.wheel_radps.shape[0])]

    def ramp_ticks(self, from_row: int, ramp_wheel_radps: np.ndarray) -> list[Tick]:
        return [(("ramp", from_row + 1 + i, tuple(w)),) for i, w in enumerate(ramp_wheel_radps)]

    def stop_ticks(self, cause: StopCause, from_row: int, ramp_len: int) -> list[Tick]:
        return [(("stop", cause, from_row + 1 + ramp_len + i),) for i in range(2)]

    def bus_load(self, bitrate: int | None) -> float | None:
        return None


def label_adapter(rows: int, rate_hz: float = 1000.0, wheel_radps: float = 10.0) -> LabelAdapter:
    table = FakeTable(np.full((rows, 3), wheel_radps), rate_hz)
    return LabelAdapter(table, "test", StreamConfig())
