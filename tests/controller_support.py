"""Shared helpers of the controller protocol tests (odrive, vesc, canopen).

Tables come from ``tests.tablemaker`` (a circle with rotation: every wheel
speed changes every row).  ``stream_virtual`` plays an adapter through the real
loop and the real python-can ``CanTransport`` on a ``virtual`` channel, with
the fake clock of ``tests.loopfakes`` so no row is ever skipped on a loaded
machine, while a second bus on the same channel (or a callback, e.g. a
``canopen`` network) receives every frame.
"""

from __future__ import annotations

import dataclasses
import time
import uuid
from pathlib import Path
from typing import Any, Callable

from streamer.loop import StreamResult, Streamer
from streamer.mission import RobotConfig, StreamConfig, parse_mission
from streamer.protocolconf import PROTOCOLS
from streamer.protocols import adapter_class
from streamer.transport import CanTransport
from tests.loopfakes import FakeClock
from tests.tablemaker import ROBOT_TOML, circle_table

DATA = Path(__file__).resolve().parent / "data"
ACCEL_RADPS2 = 400.0


def robot(kind: str = "omni4", gear_ratio: float = 1.0, directions: list[int] | None = None) -> RobotConfig:
    """An omni robot resolved by the mission parser (omni3 or omni4)."""
    toml = ROBOT_TOML.replace('kind = "omni3"', f'kind = "{kind}"')
    extra = f"gear_ratio = {gear_ratio}\n"
    if directions is not None:
        extra += f"directions = {directions}\n"
    return parse_mission(toml.format(extra=extra).encode(), "robot.toml").robot


def table(rows: int = 60, rate_hz: float = 1000.0, **robot_kw: Any) -> Any:
    """A circle table with a non-trivial speed on every wheel."""
    return circle_table(rows=rows, rate_hz=rate_hz, speed_mps=1.5, robot_config=robot(**robot_kw))


def adapter(protocol: str, tbl: Any, **config: Any) -> Any:
    """The adapter for ``protocol`` with ``[stream.<protocol>]`` fields ``config``."""
    stream = StreamConfig(rate_hz=tbl.rate_hz, protocol=protocol)
    sub = dataclasses.replace(PROTOCOLS[protocol].default_config(), **config)
    stream = dataclasses.replace(stream, config=sub)
    return adapter_class(protocol)(tbl, "can", stream)


def channel_name() -> str:
    return f"controllers-{uuid.uuid4().hex}"


def run_loop(transport: Any, adapt: Any, *, stop_after_row: int | None = None) -> StreamResult:
    """The real loop on a fake clock; ``stop_after_row`` requests a stop (operator abort)
    once that row went out, from the loop's sleep (where a signal handler would run)."""
    clock = FakeClock()
    holder: list[Streamer] = []

    def sleep_s(seconds: float) -> None:
        clock.sleep_s(seconds)
        live = holder[0].live
        if stop_after_row is not None and live is not None \
                and live.table.last_index >= stop_after_row:
            holder[0].request_stop()

    streamer = Streamer(transport, adapt, rate_hz=adapt.table.rate_hz,
                        max_wheel_accel_radps2=ACCEL_RADPS2, clock_ns=clock.clock_ns,
                        sleep_s=sleep_s)
    holder.append(streamer)
    return streamer.run()


def stream_virtual(adapt: Any, **loop_kw: Any) -> tuple[StreamResult, list[Any]]:
    """Stream ``adapt`` on a fresh virtual channel; returns the result and every frame received."""
    import can
    channel = channel_name()
    rx = can.Bus(interface="virtual", channel=channel)
    try:
        with CanTransport(interface="virtual", channel=channel) as transport:
            result = run_loop(transport, adapt, **loop_kw)
        return result, drain(rx)
    finally:
        rx.shutdown()


def drain(bus: Any) -> list[Any]:
    frames = []
    while (msg := bus.recv(0.0)) is not None:
        frames.append(msg)
    return frames


def wait_for(condition: Callable[[], bool], timeout_s: float = 20.0) -> bool:
    """Poll ``condition`` (a receiver thread catching up); bounded, not a timing assertion."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.01)
    return True


def flatten(ticks: list[tuple]) -> list[Any]:
    return [frame for tick in ticks for frame in tick]


class Responder:
    """A controller stand-in on a virtual channel: ``reply(msg)`` -> frames to send back.

    Real ODrives and VESCs are not available to the tests; this plays only their
    feedback side (what they report), so the read-back path runs end to end.
    """

    def __init__(self, channel: str, reply: Callable[[Any], list[Any]],
                 interface: str = "virtual") -> None:
        import threading
        import can
        self._bus = can.Bus(interface=interface, channel=channel)
        self._reply = reply
        self._stop = threading.Event()
        self.received = 0
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            msg = self._bus.recv(0.02)
            if msg is None:
                continue
            self.received += 1
            for frame in self._reply(msg):
                self._bus.send(frame)

    def close(self) -> None:
        self._stop.set()
        self._thread.join()
        self._bus.shutdown()


def run_session_virtual(tbl: Any, protocol: str, channel: str, **config: Any) -> Any:
    """``streamer.session.run_session`` (real loop, real clock) on a virtual channel."""
    from streamer.session import LinkOptions, run_session
    stream = adapter(protocol, tbl, **config).stream
    return run_session(tbl, stream, LinkOptions(interface="virtual", channel=channel))
