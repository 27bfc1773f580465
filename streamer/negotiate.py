"""Negotiate, then play: the handshake first, then the player of the mode it agreed.

:func:`negotiate` runs the native CONFIG handshake (for a protocol of the native
receiver, unless ``--no-handshake``), starts the STATUS reader, and returns the
:class:`~streamer.players.Player` of the mode the firmware agreed to: live, buffered
or segments (:data:`PLAYERS`, by mode name).  Segments the pre-stream check chose
(the rows do not fit the link) fall back to the rows' mode the link carries when the
firmware has none, else the stream is refused naming the load.  The options of the
handshake and of the loop are here too, with the miss policy.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Callable

import firmware_protocol as fp

from .errors import InputError, ModeRefused
from .firmwarewatch import SILENCE_MIN_MS, SILENCE_NS, Expect, SessionWatch
from .handshake import DEFAULT_HANDSHAKE_MS, Handshake, run_handshake
from .loop import DEFAULT_SPIN_NS, PhaseRecord, Streamer
from .players import BufferedPlayer, LivePlayer, Phases, Player, SegmentsPlayer
from .protocolconf import ProtocolEntry, protocol_entry
from .protocols.base import ProtocolAdapter
from .protocols.loadcheck import ModeChoice
from .safestop import StopCause

if TYPE_CHECKING:
    from .statusreader import StatusReader
    from .transport.base import Transport

AUTO = "auto"  # max_skipped: the rows of one watchdog period (native on a real link), else none
WATCHDOG_S = fp.WATCHDOG_MS / 1000.0
DRY_RUN_SILENCE_NS = 1_000_000_000  # a dry run's simulated firmware shares this process's stalls


@dataclass(frozen=True)
class PlaybackOptions:
    """Handshake and mode of the native protocol: ``mode`` live, buffered, segments or None
    (buffered when the firmware says it has a ring, else live; segments when the rows do not
    fit the link); ``lead_ms`` how far ahead buffered rows or segments go."""

    handshake: bool = True
    handshake_ms: float = DEFAULT_HANDSHAKE_MS
    mode: str | None = None
    lead_ms: float | None = None  # None: DEFAULT_LEAD_MS, in a dry run DRY_RUN_LEAD_MS
    silence_ms: float = SILENCE_NS / 1e6  # no STATUS this long while streaming: a fault

    def lead_for(self, dry_run: bool) -> float:
        """The lead in ms: the one asked for, or the default of a real or a dry run."""
        if self.lead_ms is not None:
            return self.lead_ms
        if dry_run:
            from .sim import DRY_RUN_LEAD_MS
            return DRY_RUN_LEAD_MS
        from .buffered import DEFAULT_LEAD_MS
        return DEFAULT_LEAD_MS

    def check(self, protocol: str) -> None:
        """Raises :class:`InputError` for options that contradict each other or the protocol."""
        if self.mode not in (None, "live", "buffered", "segments"):
            raise InputError(f"unknown mode {self.mode!r}", option="mode",
                             fix="use live, buffered or segments")
        if not self.handshake_ms > 0:
            raise InputError(f"must be > 0 ms, not {self.handshake_ms:g}", option="handshake_ms",
                             fix="use e.g. {handshake_ms} 500")
        if self.lead_ms is not None and not 0 < self.lead_ms <= 60_000:
            raise InputError(f"must be in (0, 60000] ms, not {self.lead_ms:g}", option="lead_ms",
                             fix="use e.g. {lead_ms} 100")
        if not SILENCE_MIN_MS <= self.silence_ms <= 10_000:
            raise InputError(f"must be in [{SILENCE_MIN_MS:g}, 10000] ms (three STATUS periods at "
                             f"least), not {self.silence_ms:g}", option="silence_ms",
                             fix=f"use e.g. {{silence_ms}} {SILENCE_NS / 1e6:g}")
        ring = self.mode in ("buffered", "segments")
        if ring and not protocol_entry(protocol).native_receiver:
            raise InputError(f"{protocol} controllers have no ring of rows or pieces: the host "
                             "cannot buffer", option="mode",
                             fix=f"drop {{mode}} {self.mode} (live is the only mode)")
        if ring and not self.handshake:
            raise InputError(f"{self.mode} mode is agreed in the handshake", option="no_handshake",
                             fix="drop {no_handshake}, or use {mode} live")

    def shakes_hands(self, entry: ProtocolEntry) -> bool:
        """Whether a stream of this protocol starts with the handshake."""
        return entry.native_receiver and self.handshake

    def may_buffer(self, entry: ProtocolEntry) -> bool:
        """Whether the handshake may choose buffered playback."""
        return self.shakes_hands(entry) and self.mode != "live"


@dataclass(frozen=True)
class LoopOptions:
    """How the host plays: the live loop's spin and miss policy (a number of rows, None, or
    ``AUTO``: see :func:`resolve_max_skipped`); ``streamer_class`` an instrumented live loop
    (it selects live mode unless a mode is asked for) and ``sleep_s`` a sleep of its own for
    either scheduler (tests inject host stalls with them)."""

    spin_ns: int = DEFAULT_SPIN_NS
    max_skipped: int | str | None = AUTO
    streamer_class: type[Streamer] = Streamer
    sleep_s: Callable[[float], None] | None = None

    def timed(self) -> dict[str, Any]:
        return {} if self.sleep_s is None else {"sleep_s": self.sleep_s}


@dataclass(frozen=True)
class Wiring:
    """What a session opened before it negotiates: the link, the adapter that encodes for it,
    the STATUS reader (None: no handshake), the bit rate the load is computed for, the
    buffered mode's lead and ring (a dry run's simulated firmware holds more than an MCU), and
    the mode the pre-stream check chose (with the segments, fitted and encoded)."""

    transport: Transport
    adapter: ProtocolAdapter
    reader: StatusReader | None
    bitrate: int | None
    lead_ms: float
    ring_rows: int
    choice: ModeChoice = ModeChoice(None)
    dry_run: bool = False


def watchdog_rows(rate_hz: float) -> int:
    """The most rows in a row a stream may skip while the firmware watchdog still sees a tick
    within ``OMNI_WATCHDOG_MS``: k skipped rows leave (k + 1) periods without a tick."""
    return max(0, math.floor(WATCHDOG_S * rate_hz + 1e-9) - 1)


def resolve_max_skipped(max_skipped: int | str | None, protocol: str, rate_hz: float,
                        dry_run: bool) -> int | None:
    """The miss policy: a number of rows, None (off), or ``AUTO``.

    ``AUTO`` is the rows of one watchdog period for a native stream on a real link,
    so a host stall that would trip the firmware's watchdog ends the stream with
    the safe stop; a dry run only reports (its simulated firmware counts the trips
    and the verdict names them), and the other protocols have no watchdog of ours.
    """
    if max_skipped != AUTO:
        return None if max_skipped is None else int(max_skipped)
    if dry_run or not protocol_entry(protocol).native_receiver:
        return None
    return watchdog_rows(rate_hz)


def live_player(wiring: Wiring, loop: LoopOptions, phases: Phases,
                handshake: Handshake | None) -> Player:
    """The fixed-rate loop; it encodes every frame here, before the first tick.  Without a
    handshake a native stream begins with STOP (reason 0): the session edge of a firmware whose
    last stream ended in a trip, so that it arms on this stream's first rows (PROTOCOL.md 5.2)."""
    table, max_skipped = wiring.adapter.table, loop.max_skipped
    assert not isinstance(max_skipped, str), "resolve_max_skipped first"
    extra: dict[str, Any] = {}
    if handshake is None and wiring.reader is not None:  # the native receiver, no handshake
        extra["start_ticks"] = wiring.adapter.stop_ticks(StopCause.END_OF_TABLE, -1, 0)
    streamer = loop.streamer_class(wiring.transport, wiring.adapter, rate_hz=table.rate_hz,
                                   max_wheel_accel_radps2=table.robot.max_wheel_accel_radps2,
                                   spin_ns=loop.spin_ns, max_skipped=max_skipped, **loop.timed(),
                                   **extra)
    streamer.phases = phases  # after the handshake's CONFIG: the log follows one list
    return LivePlayer(streamer, wiring.adapter, wiring.bitrate, handshake, reader=wiring.reader,
                      wait_baseline=handshake is not None and not wiring.dry_run)


def buffered_player(wiring: Wiring, loop: LoopOptions, phases: Phases,
                    handshake: Handshake | None) -> Player:
    """Buffered playback (its module is imported only here)."""
    from .buffered import BufferedStreamer
    assert wiring.reader is not None  # buffered mode is agreed in the handshake
    sender = BufferedStreamer(wiring.transport, wiring.adapter, wiring.reader,
                              rate_hz=wiring.adapter.table.rate_hz, lead_ms=wiring.lead_ms,
                              ring_rows=wiring.ring_rows, phases=phases, **loop.timed())
    return BufferedPlayer(sender, wiring.adapter, wiring.bitrate, handshake)


def segments_player(wiring: Wiring, loop: LoopOptions, phases: Phases,
                    handshake: Handshake | None) -> Player:
    """Segments playback: the pieces fitted and encoded before the link opened (its module is
    imported only here)."""
    from .segplay import SegmentStreamer
    plan = wiring.choice.segments
    assert wiring.reader is not None and plan is not None  # asked for only with its pieces
    sender = SegmentStreamer(wiring.transport, wiring.adapter, wiring.reader, plan,
                             rate_hz=wiring.adapter.table.rate_hz, lead_ms=wiring.lead_ms,
                             phases=phases, **loop.timed())
    return SegmentsPlayer(sender, handshake)


PlayerFactory = Callable[[Wiring, LoopOptions, Phases, "Handshake | None"], Player]
# mode name (as the handshake agreed it) -> how to build its player
PLAYERS: dict[str, PlayerFactory] = {"live": live_player, "buffered": buffered_player,
                                     "segments": segments_player}


def negotiate(wiring: Wiring, playback: PlaybackOptions, loop: LoopOptions,
              phases: Phases) -> Player:
    """The handshake (when there is a reader), then the player of the agreed mode.

    ``phases`` receives the CONFIG ticks sent (the ``--log`` follows it), then whatever the
    player sends.  Raises :class:`InputError` (exit 2) for a mismatch the firmware reports
    and :class:`~streamer.errors.FirmwareError` (exit 1) when it does not answer.
    """
    handshake, reader = None, wiring.reader
    if reader is not None:
        if playback.handshake:
            handshake = _agree(wiring, reader, playback, phases)
        reader.begin(session_watch(handshake, wiring, int(playback.silence_ms * 1e6)))
        reader.start()
    mode = "live" if handshake is None else mode_name(handshake.mode)
    player = PLAYERS[mode](wiring, loop, phases, handshake)
    if reader is not None and reader.watch is not None:  # a fault the reader sees stops the player
        reader.watch.on_fault = lambda _fault: player.request_stop(StopCause.FAULT)
    return player


def session_watch(handshake: Handshake | None, wiring: Wiring,
                  silence_ns: int = SILENCE_NS) -> SessionWatch:
    """The watch of the session the handshake opened: its boot id and session; silence is a
    fault on a real link (a dry run's simulated firmware: buffered only, after a second, as its
    lead; live it ticks with the host's frames), a trip too.  Without a handshake: passive."""
    rate_hz = wiring.adapter.table.rate_hz
    if handshake is None:
        return SessionWatch(Expect(None, None, None, rate_hz, trips=not wiring.dry_run))
    silence: int | None = silence_ns
    if wiring.dry_run:
        silence = DRY_RUN_SILENCE_NS if handshake.buffered else None
    return SessionWatch(Expect(handshake.boot_id, handshake.session_id, silence, rate_hz,
                               trips=not wiring.dry_run))


def _agree(wiring: Wiring, reader: StatusReader, playback: PlaybackOptions,
           phases: Phases) -> Handshake:
    """The handshake; segments the load check chose that the firmware does not play: the rows'
    fallback, or :class:`InputError` naming the load."""
    try:
        return shake_hands(wiring.transport, reader, wiring.adapter, playback, phases)
    except ModeRefused as err:
        choice = wiring.choice
        if playback.mode != "segments" or not choice.rows_need:
            raise
        if choice.fallback is None:
            supports = ", ".join(m.name.lower() for m in fp.Mode if m & err.supported and m.name)
            raise InputError(f"{choice.rows_need}; the firmware does not play segments (it "
                             f"supports {supports})", source="handshake", field="bus load",
                             fix="flash a firmware built with OMNI_RX_SEGMENTS "
                                 "(firmware_protocol/FIRMWARE.md), lower the rate, or use a "
                                 "faster link") from err
        rows, later = dataclasses.replace(playback, mode=choice.fallback), Phases()
        try:
            return shake_hands(wiring.transport, reader, wiring.adapter, rows, later)
        finally:
            phases.extend(later)  # after the first CONFIG: the log keeps the order


def shake_hands(transport: Transport, reader: StatusReader, adapter: ProtocolAdapter,
                playback: PlaybackOptions, phases: Phases) -> Handshake:
    """CONFIG and its echo (:func:`streamer.handshake.run_handshake`); the CONFIG frames are
    frames sent too: they go into ``phases`` first, whatever the outcome."""
    sent: list[tuple[Any, int]] = []
    try:
        return run_handshake(transport, reader, adapter.table, adapter.stream.base_id,
                             playback.mode, playback.handshake_ms / 1000, sent)
    finally:
        phases.insert(0, sent_phase(sent))


def mode_name(mode: fp.Mode) -> str:
    """``live``, ``buffered``, ``segments``: the name a player is registered under."""
    return (mode.name or str(int(mode))).lower()


def sent_phase(sent: list[tuple[Any, int]]) -> tuple[list[Any], PhaseRecord]:
    """Ticks sent outside the loop (the handshake's CONFIG), as a phase the log can follow."""
    rec = PhaseRecord.for_ticks(len(sent))
    for c, (_tick, t_ns) in enumerate(sent):
        rec.index[c], rec.sent_ns[c] = c, t_ns
    rec.count = len(sent)
    return [tick for tick, _ in sent], rec
