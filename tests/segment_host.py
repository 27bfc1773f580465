"""A minimal segments host for the emulator tests (test equipment, not the streamer's player): over
a real pty with pyserial, the protocol-3 handshake asking for SEGMENTS, CLEAR, the pieces within
the lead, PLAY, refills as the firmware's CLOCK pages move its play index (and ``ring_free``
allows), SEGMENT_END, STOP once the firmware's pages show the end played (its play index at the end, PLAYING
clear),
with optional faults: a piece held back and resent later, a STOP mid-table."""

from __future__ import annotations

import re
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import serial

from firmware_protocol import (ControlClear, ControlConfigA, ControlConfigB, ControlPlay, ControlSession, Mode,
                               SerialControl, SerialStatus, SerialStreamDecoder, StatusFlag,
                               encode_serial_frame, encode_serial_stop)
from firmware_protocol.messages import StatusBuffer, StatusClock, StatusEchoA, StatusEchoB, StatusState
from firmware_protocol.segstream import SegmentStream
from streamer.examples import path as example_path
from streamer.mission import load_mission
from streamer.tablebuild import build_table

RATE_HZ = 1000.0


def omni4_table(name: str):
    """Example ``name`` planned for an omni4 base (its [robot] kind line replaced)."""
    text = re.sub(r'(?m)^kind = "\w+"', 'kind = "omni4"', Path(example_path(name)).read_text())
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / f"{name}.toml").write_text(text)
        table, _ = build_table(load_mission(Path(tmp) / f"{name}.toml"))
    return table


@dataclass
class HostRun:
    """What the host saw and did."""

    echo_a: StatusEchoA | None = None
    echo_b: StatusEchoB | None = None
    bytes_sent: int = 0
    play_started_s: float = 0.0
    ended_s: float = 0.0
    resent: list[tuple[int, int]] = field(default_factory=list)   # (piece, play index when resent)
    max_level: int = 0
    stopped_at: int | None = None


class SegmentHost:
    def __init__(self, path: str, stream: SegmentStream, wheels: int, accel_step: int, scale: float,
                 lead_ticks: int = 200, session: int = 0x5E61, rate_hz: float = RATE_HZ) -> None:
        self.port = serial.Serial(path, 115200, timeout=0, exclusive=True)
        self.stream, self.wheels, self.accel, self.scale = stream, wheels, accel_step, scale
        self.lead, self.session, self.rate_hz = lead_ticks, session, rate_hz
        self.decoder = SerialStreamDecoder()
        self.play = 0                 # the firmware's play index (relative: seq0 = 0), last seen
        self.clock: tuple[float, int, int] | None = None  # (host time, tick, play) of the last CLOCK page
        self.status = StatusFlag(0)
        self.run = HostRun()

    def close(self) -> None:
        self.port.close()

    def send(self, frame: bytes) -> None:
        self.port.write(frame)
        self.run.bytes_sent += len(frame)

    def control(self, op: object) -> None:
        self.send(encode_serial_frame(SerialControl(0, op)))  # type: ignore[arg-type]

    def poll(self) -> list[object]:
        pages = [m.page for m in self.decoder.feed(self.port.read(4096)) if isinstance(m, SerialStatus)]
        now = time.monotonic()
        for page in pages:
            if isinstance(page, StatusClock):
                self.play, self.clock = page.seq, (now, page.tick, page.seq)
            elif isinstance(page, StatusBuffer):
                self.run.max_level = max(self.run.max_level, page.level)
            elif isinstance(page, StatusState):
                self.status = page.status
            elif isinstance(page, StatusEchoA):
                self.run.echo_a = page
            elif isinstance(page, StatusEchoB):
                self.run.echo_b = page
        return pages

    def handshake(self, timeout_s: float = 5.0) -> None:
        token = 0x21
        self.control(ControlSession(token, self.session))
        self.control(ControlConfigA(token, self.wheels, Mode.SEGMENTS, round(self.rate_hz * 1000)))
        self.control(ControlConfigB(token, self.accel, self.scale))
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            for page in self.poll():
                if isinstance(page, StatusState) and page.session == self.session and self.run.echo_b:
                    return
            time.sleep(0.002)
        raise AssertionError(f"no handshake answer: {self.run}")

    def _piece_due(self, i: int) -> bool:
        return self.stream.ring_free[i] + 2 <= self.play and self.stream.start[i] < self.play + self.lead

    def _end_time(self) -> float | None:
        """Host time of the firmware's end tick, from the last CLOCK page (nominal rate)."""
        if self.clock is None:
            return None
        t, _tick, play = self.clock
        return t + (self.stream.rows - play) / self.rate_hz

    def stream_table(self, hold_back: int | None = None, resend_after: int = 0,
                     stop_at: int | None = None, timeout_s: float = 60.0) -> HostRun:
        """CLEAR, fill, PLAY, refill, END, STOP.  ``hold_back``: that piece is not sent with the
        others but ``resend_after`` ticks after its start; ``stop_at``: STOP once the play index
        passes it (mid-table)."""
        s = self.stream
        self.control(ControlClear(s.seq0))
        sent = 0
        while sent < s.pieces and s.ring_free[sent] == 0 and s.start[sent] < self.lead:
            if sent != hold_back:
                self.send(s.frames[sent][0])
            sent += 1
        self.control(ControlPlay())
        self.run.play_started_s = time.monotonic()
        end_sent, deadline = False, time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.poll()
            while sent < s.pieces and self._piece_due(sent):
                if sent != hold_back:
                    self.send(s.frames[sent][0])
                sent += 1
            if hold_back is not None and not self.run.resent and sent > hold_back \
                    and self.play >= s.start[hold_back] + resend_after:
                self.send(s.frames[hold_back][0])
                self.run.resent.append((hold_back, self.play))
            if sent == s.pieces and not end_sent:
                self.send(s.end[0])
                end_sent = True
            if stop_at is not None and self.play >= stop_at:
                self.run.stopped_at = self.play
                break
            end = self._end_time()
            played_out = self.play >= s.rows and not self.status & StatusFlag.PLAYING
            # the end confirmed by the firmware (never a guess: a STOP early would cut the table);
            # past the end its watchdog trips 20 ms after the last tick if the STOP is later than that
            if end_sent and (played_out or (end is not None and time.monotonic() >= end + 0.5)):
                break
            time.sleep(0.001)
        for k in range(3):
            self.send(encode_serial_stop(k, 0))
        self.run.ended_s = time.monotonic()
        return self.run
