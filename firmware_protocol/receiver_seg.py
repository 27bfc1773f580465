"""The receiver's segments mode: per-wheel rings of polynomial pieces, filled by the receive side
(CAN SEGMENT_HEAD + SEGMENT_DATA fragments, serial SEGMENT frames) and played by the tick, one
value per wheel and tick exactly as ``omni_seg_eval`` gives it.  A mixin of ``receiver.Receiver``,
the twin of the ``OMNI_RX_SEGMENTS`` parts of ``c/omni_receiver.h`` (PROTOCOL.md 5.8).

A piece is known by its wheel and its number (its index in the wheel's run of pieces, from 0 at
CLEAR, carried mod 32) and plays from its start tick (row seq space).  The receive side takes
number m into slot ``m mod N`` when m is within N pieces of the one the wheel plays (N = the ring,
at most 16: half of the 5-bit number, so a late copy of a played piece is refused).  At each tick a
wheel plays the piece covering the tick; a piece missing at its start is a *hole* (the wheel holds
its last value) while a later piece of that wheel is queued, else an *underrun*; a piece arriving
late joins at its place (local tick = tick - start); when the next piece is due the missing one is
skipped.  ``level`` = the ticks every wheel has covered without a gap, ahead of the play index.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from .definition import (SEGMENT_FRAGMENT_BYTES, SEGMENT_MAX_COEFFS, SEGMENT_NUMBER_MOD, SEGMENT_RING_PIECES,
                         Mode)
from .errors import EncodeError
from .messages import ControlSegmentData, ControlSegmentEnd, ControlSegmentHead
from .receiver_types import Counters, ReceiverConfig
from .segments import MAX_PIECE_TICKS, eval_words

PLAYED, HELD, UNDERRUN = 0, 1, 2
_HALF = 0x8000
_LOOKS = 4  # pieces a wheel may pass over in one tick (played, late or skipped) before it holds


def check_ring(pieces: int) -> int:
    """``OMNI_RX_SEGMENTS``: 0 (no segments) or a power of two 2..16."""
    if pieces and (pieces < 2 or pieces & (pieces - 1) or pieces > SEGMENT_RING_PIECES):
        raise EncodeError(f"segment_pieces = {pieces}; expected 0 or a power of two 2..{SEGMENT_RING_PIECES}")
    return pieces


@dataclass
class WheelPlay:
    """One wheel's place in its pieces (the tick's ``omni_rx_seg_wheel_t``)."""

    loaded: bool = False
    played: bool = False       # the loaded piece gave at least one value
    num: int = 0               # number of the piece loaded, or awaited
    start: int = 0
    words: tuple[int, ...] = ()
    last: int = 0              # the value held in a hole
    through_num: int = 0       # the first piece not known to follow without a gap
    through_tick: int = 0      # where that gapless run of pieces ends


@dataclass
class Assembly:
    """A CAN piece being assembled from its fragments."""

    wheel: int
    num5: int
    start: int
    head: int
    need: int
    data: bytearray = field(default_factory=bytearray)
    next_fragment: int = 1


class SegmentSide:
    """Segment rings: receive side (``_seg_*`` fed by the receive side) and tick side."""

    cfg: ReceiverConfig
    c: Counters
    mode: Mode
    play: int
    play_epoch: int
    playing: bool
    _isr_epoch: int
    seg_pieces: int
    _events: list[tuple]

    def _init_segments(self, pieces: int) -> None:
        self.seg_pieces = check_ring(pieces)
        wheels = self.cfg.wheels
        self._seg_slots: list[dict[int, tuple[int, int, int, tuple[int, ...]]]] = [{} for _ in range(wheels)]
        self._seg_isr_base = [0] * wheels
        self._seg_isr_head = [0] * wheels
        self._seg_head_pub = [(1, 0)] * wheels
        self._seg_base_pub = [(1, 0)] * wheels
        self._seg_scrub = 0
        self._asm: Assembly | None = None
        self._asm_discarding = False
        self._asm_dropped = (0, 0)
        self._seg_end: int | None = None
        self._seg_end_epoch = 0
        self.wheel_play = [WheelPlay() for _ in range(wheels)]

    # ---- receive side ---------------------------------------------------------------------

    def _seg_new_epoch(self, epoch: int) -> None:
        """A STOP or CLEAR: every ring emptied (numbers restart at 0); one slot scrubbed."""
        if not self.seg_pieces:
            return
        wheel, slot = divmod(self._seg_scrub, self.seg_pieces)
        if wheel < len(self._seg_slots):
            self._seg_slots[wheel].pop(slot, None)
        self._seg_scrub = (self._seg_scrub + 1) % (self.seg_pieces * len(self._seg_slots))
        self._seg_isr_base = [0] * self.cfg.wheels
        self._seg_isr_head = [0] * self.cfg.wheels
        self._seg_head_pub = [(epoch, 0)] * self.cfg.wheels

    def _seg_window_base(self, wheel: int) -> int:
        epoch, base = self._seg_base_pub[wheel]
        return base if epoch == self._isr_epoch else self._seg_isr_base[wheel]

    def _seg_piece(self, wheel: int, num5: int, start: int, words: tuple[int, ...]) -> None:
        """A complete piece from either link: checked, then stored in its wheel's ring."""
        if (not self.seg_pieces or self.mode != Mode.SEGMENTS or wheel >= self.cfg.wheels
                or words[0] & MAX_PIECE_TICKS == 0):
            self.c.rejected_pieces += 1
            return
        base = self._seg_window_base(wheel)
        offset = (num5 - base) % SEGMENT_NUMBER_MOD
        if offset >= self.seg_pieces:
            self.c.rejected_pieces += 1
            return
        num = (base + offset) & 0xFFFF
        self._seg_slots[wheel][num & (self.seg_pieces - 1)] = (self._isr_epoch, num, start & 0xFFFF, words)
        head_dist = (self._seg_isr_head[wheel] - base) & 0xFFFF
        if head_dist > self.seg_pieces:
            head_dist = 0
        if offset + 1 > head_dist:
            self._seg_isr_head[wheel] = (num + 1) & 0xFFFF
        self._seg_head_pub[wheel] = (self._isr_epoch, self._seg_isr_head[wheel])
        self.c.queued_pieces += 1

    def _seg_serial(self, tag: int, start: int, head: int, coeff: tuple[int, ...]) -> None:
        if len(coeff) != (head >> 15 & 3) + 1:
            self.c.rejected_pieces += 1
            return
        words = (head, *(c & 0xFFFFFFFF for c in coeff)) + (0,) * (SEGMENT_MAX_COEFFS - len(coeff))
        self._seg_piece(tag & 7, tag >> 3, start, words)

    def _seg_broken(self, tag: int | None = None) -> None:
        """A partial piece dropped (another CONTROL, or a DATA frame that does not continue it), and
        a stray DATA frame (``tag``): each broken piece counted once, by its wheel and number mod 8."""
        a = self._asm
        if a is not None:
            self.c.broken_pieces += 1
            self._asm, self._asm_discarding, self._asm_dropped = None, True, (a.wheel, a.num5 & 7)
        if tag is None:
            return
        ident = (tag & 7, tag >> 5)
        if not (self._asm_discarding and ident == self._asm_dropped):
            self.c.broken_pieces += 1
        self._asm_discarding, self._asm_dropped = True, ident

    def _seg_control(self, op: object) -> bool:
        """SEGMENT_HEAD / SEGMENT_DATA (True), or any other CONTROL (False: it drops a partial piece).
        Built without segments, the three SEGMENT opcodes are unknown ones (``bad_frame``, True)."""
        if not self.seg_pieces:
            if isinstance(op, (ControlSegmentHead, ControlSegmentData, ControlSegmentEnd)):
                self.c.bad_frame += 1
                return True
            return False
        if isinstance(op, ControlSegmentHead):
            if self._asm is not None:
                self.c.broken_pieces += 1
            self._asm_discarding = False
            self._asm = Assembly(op.tag & 7, op.tag >> 3, op.start, op.head, 4 * ((op.head >> 15 & 3) + 1))
            return True
        if not isinstance(op, ControlSegmentData):
            if self._asm is not None:
                self._seg_broken()
            return False
        a = self._asm
        if (a is None or op.tag & 7 != a.wheel or op.tag >> 3 & 3 != a.next_fragment
                or op.tag >> 5 != a.num5 & 7):
            self._seg_broken(op.tag)
            return True
        a.data += bytes(op.data[:min(SEGMENT_FRAGMENT_BYTES, a.need - len(a.data))])
        a.next_fragment += 1
        if len(a.data) == a.need:
            self._asm = None
            coeffs = [int.from_bytes(a.data[i:i + 4], "little") for i in range(0, a.need, 4)]
            words = (a.head, *coeffs) + (0,) * (SEGMENT_MAX_COEFFS - len(coeffs))
            self._seg_piece(a.wheel, a.num5, a.start, words)
        return True

    # ---- tick side ------------------------------------------------------------------------

    def _seg_reset(self, tick: int) -> None:
        """CLEAR (tick = its seq) or STOP (the play index): nothing loaded, numbers from 0."""
        for s in self.wheel_play:
            s.loaded = s.played = False
            s.num = s.through_num = s.last = 0
            s.through_tick = tick & 0xFFFF
        self._seg_end = None

    def _seg_end_event(self, end: int, epoch: int) -> None:
        if self.mode == Mode.SEGMENTS and epoch == self.play_epoch:
            self._seg_end, self._seg_end_epoch = end, epoch
        else:
            self.c.ignored += 1

    def _seg_slot(self, wheel: int, num: int) -> tuple[int, int, int, tuple[int, ...]] | None:
        slot = self._seg_slots[wheel].get(num & (self.seg_pieces - 1))
        if slot is None or slot[0] != self.play_epoch or slot[1] != num & 0xFFFF:
            return None
        return slot

    def _seg_queued_after(self, wheel: int, num: int) -> bool:
        epoch, head = self._seg_head_pub[wheel]
        return epoch == self.play_epoch and 0 < (head - num) & 0xFFFF <= self.seg_pieces

    def _seg_load(self, s: WheelPlay, slot: tuple[int, int, int, tuple[int, ...]]) -> None:
        s.loaded, s.played, s.num, s.start, s.words = True, False, slot[1], slot[2], slot[3]

    def _seg_value(self, wheel: int, t: int) -> int:
        """PLAYED, HELD or UNDERRUN for wheel ``wheel`` at tick ``t`` (its value in ``last``)."""
        s = self.wheel_play[wheel]
        for _ in range(_LOOKS):
            if s.loaded:
                u = (t - s.start) & 0xFFFF
                if u < s.words[0] & MAX_PIECE_TICKS:
                    s.last, s.played = eval_words(s.words, u), True
                    return PLAYED
                if u >= _HALF:
                    return HELD                  # its start is still ahead of the tick
                if not s.played:
                    self.c.skipped_pieces += 1   # every tick of it had passed when it came
                s.loaded, s.num = False, (s.num + 1) & 0xFFFF
                continue
            slot = self._seg_slot(wheel, s.num)
            if slot is None:
                after = self._seg_slot(wheel, s.num + 1)
                if after is None or (t - after[2]) & 0xFFFF >= _HALF:
                    return HELD if self._seg_queued_after(wheel, s.num) else UNDERRUN
                self.c.skipped_pieces += 1       # the next piece is due: the missing one is lost
                slot = after
            self._seg_load(s, slot)
        return HELD

    def _seg_extend(self) -> None:
        """Move each wheel's gapless run ahead over the pieces queued (2 per tick at most)."""
        for w, s in enumerate(self.wheel_play):
            if (s.through_num - s.num) & 0xFFFF >= _HALF:
                s.through_num, s.through_tick = s.num, (s.start if s.loaded else self.play)
            for _ in range(2):
                slot = self._seg_slot(w, s.through_num)
                if slot is None or slot[2] != s.through_tick:
                    break
                s.through_tick = (s.through_tick + (slot[3][0] & MAX_PIECE_TICKS)) & 0xFFFF
                s.through_num = (s.through_num + 1) & 0xFFFF

    def seg_level(self) -> int:
        """Ticks ahead of the play index that every wheel covers without a gap."""
        level = 0xFFFF
        for s in self.wheel_play:
            ahead = (s.through_tick - self.play) & 0xFFFF
            level = min(level, ahead if ahead < _HALF else 0)
        return level

    def _seg_publish_bases(self) -> None:
        self._seg_base_pub = [(self.play_epoch, s.num) for s in self.wheel_play]
