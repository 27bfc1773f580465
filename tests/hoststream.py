"""Support of the host-side handshake and buffered-playback tests: a short planned table, a
simulated base with its own configuration on a virtual channel, and a host stall injected into
the scheduler's sleep (a real stall of the sending thread; the simulated base runs on)."""

from __future__ import annotations

import os
import signal
import time
import uuid
from pathlib import Path
from typing import Any, Callable

from streamer.mission import load_mission
from streamer.tablebuild import build_table

SHORT_MISSION = """
[units]
length = "m"
angle = "deg"
[path]
posture = "cycloidal"
[robot]
kind = "omni3"
wheel_radius = 0.05
base_radius = 0.20
max_wheel_speed = 60.0
max_wheel_accel = 400.0
[stream]
rate_hz = {rate}
[[waypoints]]
x = 0.0
y = 0.0
v = 0.0
heading = 0
theta = 0
[[waypoints]]
x = {half}
y = 0.1
v = {speed}
heading = 10
theta = 20
[[waypoints]]
x = {end}
y = 0.0
v = 0.0
heading = -10
theta = 30
"""


def short_mission(tmp_path: Path, length_m: float = 0.6, speed_mps: float = 0.6,
                  rate_hz: float = 1000.0) -> Path:
    path = tmp_path / "mission.toml"
    path.write_text(SHORT_MISSION.format(half=length_m / 2, end=length_m, speed=speed_mps,
                                         rate=rate_hz))
    return path


def short_table(tmp_path: Path, **kw: Any) -> Any:
    table, _ = build_table(load_mission(short_mission(tmp_path, **kw)))
    return table


def channel() -> str:
    return f"host-{uuid.uuid4().hex}"


class StallOnce:
    """A ``sleep_s`` for the scheduler: sleeps as asked, and once, ``after_s`` after its first
    call, stalls the calling thread for ``stall_s`` (or runs ``action`` instead)."""

    def __init__(self, after_s: float, stall_s: float = 0.0,
                 action: Callable[[], None] | None = None) -> None:
        self.after_s, self.stall_s, self.action = after_s, stall_s, action
        self.t0: float | None = None
        self.fired_at: float | None = None

    def __call__(self, seconds: float) -> None:
        time.sleep(seconds)
        now = time.monotonic()
        if self.t0 is None:
            self.t0 = now
        if self.fired_at is None and now - self.t0 >= self.after_s:
            self.fired_at = now
            if self.action is not None:
                self.action()
            else:
                time.sleep(self.stall_s)


def sigint_self() -> None:
    os.kill(os.getpid(), signal.SIGINT)
