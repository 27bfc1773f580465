"""A segments stream on a fake clock, against the receiver's Python twin (``firmware_protocol``
``Receiver``, cross-tested with the C receiver): the streamer's real ``SegmentStreamer``, its real
``StatusReader`` and the real encoded pieces; between them a CAN link of this module that delivers
each frame ``delay_ns`` after it was sent (or drops the sends a test names) and ticks the receiver
every period of fake time, feeding its STATUS frames back to the reader.  Deterministic: what a
test asserts is what the firmware did, tick by tick, not what the host believes."""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import Any, Callable, Sequence

import can
import numpy as np

import firmware_protocol as fp
from streamer.protocols.native import NativeAdapter
from streamer.segplan import SegmentPlan
from streamer.segplay import SegmentStreamer
from streamer.statusreader import StatusReader
from streamer.transport.base import Transport
from tests.loopfakes import FakeClock

_FRAME = struct.Struct("=IB3x8s")  # struct can_frame
SESSION = 0x2121


@dataclass
class Ticked:
    """Per firmware tick: state, the row it played (seq, -1: none) and the outputs."""

    state: list[int] = field(default_factory=list)
    seq: list[int] = field(default_factory=list)
    out: list[tuple[int, ...]] = field(default_factory=list)


class TwinLink(Transport):
    """CAN between the host and a :class:`fp.Receiver`, on ``clock``'s fake time."""

    kind = "can"

    def __init__(self, clock: FakeClock, rx: fp.Receiver, period_ns: int, *, delay_ns: int = 0,
                 drop: Callable[[int, tuple[int, bytes]], bool] | None = None) -> None:
        super().__init__(description="twin link")
        self.clock, self.rx, self.period_ns, self.delay_ns = clock, rx, period_ns, delay_ns
        self.drop = drop or (lambda k, frame: False)
        self.reader: StatusReader | None = None
        self.in_flight: list[tuple[int, int, bytes]] = []  # (arrival ns, id, data)
        self.to_host: list[can.Message] = []
        self.next_tick_ns = clock.now_ns + period_ns
        self.sends = 0
        self.ticked = Ticked()

    def _open(self) -> None:
        pass

    def _close(self) -> None:
        pass

    def _send_tick(self, frames: Sequence[Any]) -> None:
        for record in frames:
            can_id, dlc, data = _FRAME.unpack(record)
            frame = (can_id, bytes(data[:dlc]))
            if not self.drop(self.sends, frame):
                self.in_flight.append((self.clock.now_ns + self.delay_ns, *frame))
            self.sends += 1

    def _receive(self, timeout_s: float) -> Any:
        return self.to_host.pop(0) if self.to_host else None

    def _tick(self, at_ns: int) -> None:
        due = [f for f in self.in_flight if f[0] <= at_ns]
        self.in_flight = [f for f in self.in_flight if f[0] > at_ns]
        for _, can_id, data in due:
            self.rx.feed_can(can_id, False, False, len(data), data)
        taken = self.rx.rows_taken
        self.rx.tick()
        snap = self.rx.snapshot()
        self.ticked.state.append(int(snap.state))
        row = self.rx.last_row
        self.ticked.seq.append(row.seq if row is not None and self.rx.rows_taken != taken else -1)
        self.ticked.out.append(tuple(snap.wheel_lsb))
        while (tx := self.rx.poll_can_tx()) is not None:
            self.to_host.append(can.Message(arbitration_id=tx[0], data=tx[1], is_extended_id=False))

    def run_until(self, end_ns: int) -> None:
        """The firmware's ticks up to ``end_ns``; the host's reader (a thread of its own, which a
        stall of the sender does not stop) reads what they sent."""
        while self.next_tick_ns <= end_ns:
            self._tick(self.next_tick_ns)
            self.next_tick_ns += self.period_ns
        if self.reader is not None:
            while self.to_host:
                self.reader.poll(0)

    def sleep_s(self, seconds: float) -> None:
        self.clock.sleep_s(seconds)
        self.run_until(self.clock.now_ns)


def handshake(link: TwinLink, wheels: int, base_id: int = fp.DEFAULT_BASE_ID) -> None:
    """CONFIG with mode SEGMENTS straight into the receiver (the session the player runs in)."""
    cfg = link.rx.cfg
    ops = (fp.ControlSession(1, SESSION), fp.ControlConfigA(1, wheels, fp.Mode.SEGMENTS, cfg.rate_mhz),
           fp.ControlConfigB(1, cfg.accel_step_lsb, struct.unpack("<f", struct.pack("<f", cfg.scale_radps_per_lsb))[0]))
    for op in ops:
        can_id, data = fp.encode_can_frame(op, base_id)
        link.rx.feed_can(can_id, False, False, len(data), data)
    link.run_until(link.clock.now_ns + 2 * link.period_ns)
    link.to_host.clear()


@dataclass
class TwinRun:
    streamer: SegmentStreamer
    link: TwinLink
    result: Any
    report: Any

    def played(self) -> tuple[np.ndarray, np.ndarray]:
        """(seq, outputs) of each tick that played a row of the table, in order."""
        seq = np.array(self.link.ticked.seq)
        keep = seq >= 0
        out = np.array(self.link.ticked.out, dtype=np.int64)
        return seq[keep], out[keep]

    def counter(self, name: str) -> int:
        return self.link.rx.snapshot().counter(name)


def run_twin(table: Any, plan: SegmentPlan, *, lead_ms: float = 100.0, ring: int = 16,
             delay_ns: int = 0, drop: Callable[[int, tuple[int, bytes]], bool] | None = None,
             stall: tuple[float, float] | None = None,
             stop_at_s: float | None = None) -> TwinRun:
    """Stream ``plan`` to a twin receiver with rings of ``ring`` pieces; ``stall`` = (after s,
    for s) stalls the host's thread once; ``stop_at_s`` requests a stop then."""
    clock = FakeClock(read_step_ns=1_000)
    period_ns = int(round(1e9 / table.rate_hz))
    accel = int(np.abs(np.diff(table.payload_lsb().astype(np.int64), axis=0)).max()) + 40
    cfg = fp.ReceiverConfig(table.n_wheels, fp.DEFAULT_BASE_ID, accel, round(table.rate_hz * 1000),
                            table.scale_radps_per_lsb, modes=fp.Mode.LIVE | fp.Mode.BUFFERED | fp.Mode.SEGMENTS)
    rx = fp.Receiver(cfg, segment_pieces=ring)
    link = TwinLink(clock, rx, period_ns, delay_ns=delay_ns, drop=drop).open()
    assert isinstance(link, TwinLink)
    handshake(link, table.n_wheels)
    reader = StatusReader(link, fp.DEFAULT_BASE_ID, clock_ns=clock.clock_ns)
    link.reader = reader
    t0 = clock.now_ns
    sleep = link.sleep_s
    streamer: SegmentStreamer

    stalled = []

    def host_sleep(seconds: float) -> None:
        sleep(seconds)
        elapsed_s = (clock.now_ns - t0) / 1e9
        if stall is not None and elapsed_s >= stall[0] and not stalled:
            stalled.append(clock.now_ns)
            sleep(stall[1])
        if stop_at_s is not None and elapsed_s >= stop_at_s:
            streamer.request_stop()

    adapter = NativeAdapter(table, "can", table.stream)
    streamer = SegmentStreamer(link, adapter, reader, plan, rate_hz=table.rate_hz, lead_ms=lead_ms,
                               clock_ns=clock.clock_ns, sleep_s=host_sleep)
    result, report = streamer.run()
    link.run_until(clock.now_ns + 200 * period_ns)  # the firmware after the STOP
    return TwinRun(streamer, link, result, report)
