"""Segments-mode event scripts for the receiver cross-test: a fitted example table, its pieces
encoded by ``firmware_protocol.segstream`` for CAN or serial, and a simulated host that keeps a lead
of pieces in the firmware's rings (as ``ring_free`` allows), with faults on the way."""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from firmware_protocol import ControlClear, Mode, StopReason
from firmware_protocol.receiver import ReceiverConfig
from firmware_protocol.segments import Piece
from firmware_protocol.segstream import SegmentStream, encode_segment_end, encode_segments
from streamer.examples import path as example_path
from streamer.mission import load_mission
from streamer.segments import fit_payload
from streamer.tablebuild import build_table

from .receiver_scripts import PLAY, Event, can, config, control, stop, ticks


@dataclass(frozen=True)
class Fitted:
    """An example table as rows and as pieces: ``values`` is what the evaluator gives at each tick."""

    name: str
    payload: np.ndarray        # (rows, wheels) int16
    wheels: tuple[tuple[Piece, ...], ...]
    values: np.ndarray         # (rows, wheels) int16

    @property
    def rows(self) -> int:
        return int(self.payload.shape[0])


@functools.lru_cache(maxsize=None)
def fitted(name: str) -> Fitted:
    table, _ = build_table(load_mission(example_path(name)))
    payload = table.payload_lsb()
    fit = fit_payload(payload)
    return Fitted(name, payload, fit.wheels, fit.values())


def piece_events(stream: SegmentStream, i: int) -> list[Event]:
    """The frames of piece ``i`` as script events."""
    if stream.link == "can":
        return can(stream.messages[i])  # type: ignore[arg-type]
    return [("serial", stream.messages[i][0])]


def end_events(cfg: ReceiverConfig, stream: SegmentStream, end: int | None = None) -> list[Event]:
    frame = encode_segment_end(stream.seq0 + stream.rows if end is None else end, stream.link, cfg.base_id)
    return can([frame]) if isinstance(frame, tuple) else [("serial", frame)]


Fault = Callable[[int, int, list[Event]], list[Event]]  # (piece index, tick, its events) -> sent events


def session(cfg: ReceiverConfig, stream: SegmentStream, lead_ticks: int = 150, fault: Fault | None = None,
            resend: Iterable[tuple[int, int]] = (), end: bool = True, tail: int = 40,
            late: int = 0) -> list[Event]:
    """A host streaming ``stream``: handshake (SEGMENTS), CLEAR(seq0), the pieces within the lead,
    PLAY, then before each firmware tick k the pieces the ring takes (``ring_free <= k``) within the
    lead; ``fault`` may change what goes out for a piece; ``resend`` = (piece, tick) sends a piece
    (again) at that tick; END once every piece went; STOP 0 after the table (``late`` ticks later),
    then ``tail`` ticks."""
    link = stream.link
    events = config(cfg, Mode.SEGMENTS, link) + ticks(1) + control(cfg, ControlClear(stream.seq0 & 0xFFFF), link)
    later: dict[int, list[int]] = {}
    for piece, at in resend:
        later.setdefault(at, []).append(piece)
    sent, end_sent = 0, False
    for k in range(stream.rows + 2):
        while sent < stream.pieces and stream.ring_free[sent] <= k and stream.start[sent] < k + lead_ticks:
            frames = piece_events(stream, sent)
            events += fault(sent, k, frames) if fault else frames
            sent += 1
        for piece in later.get(k, []):
            events += piece_events(stream, piece)
        if sent == stream.pieces and end and not end_sent:
            events += end_events(cfg, stream)
            end_sent = True
        if k == 0:
            events += control(cfg, PLAY, link)
        events += ticks(1)
    return events + ticks(late) + stop(cfg, StopReason.END_OF_TABLE, link) + ticks(tail)


def tick_lines(trace: list[str]) -> list[list[str]]:
    """The fields before the first '|' of every tick line: T ticks state seq mode status playing
    play level session."""
    return [line.split("|")[0].split() for line in trace if line.startswith("T ")]


def armed_rows(trace: list[str], seq0: int) -> list[tuple[int, tuple[int, ...]]]:
    """(row index, applied output) of every ARMED tick, the row index from its seq (relative to seq0)."""
    out = []
    for line in trace:
        if line.startswith("T "):
            head, wheels, _ = line.split("|")
            fields = head.split()
            if fields[2] == "ARMED":
                out.append(((int(fields[3]) - seq0) & 0xFFFF, tuple(int(w) for w in wheels.split())))
    return out


def encoded(name: str, link: str, seq0: int, ring: int = 16, base_id: int = 0x100) -> tuple[Fitted, SegmentStream]:
    f = fitted(name)
    return f, encode_segments(f.wheels, link, seq0, base_id, ring)
