"""Value types of the receiver twin: its configuration, counters and published snapshot
(``omni_rx_config_t``, ``omni_rx_counters_t``, ``omni_rx_output_t`` of ``c/omni_receiver.h``)."""

from __future__ import annotations

import struct
from dataclasses import dataclass, field, fields

from ._checks import check_base_id, check_int
from .definition import MAX_WHEELS, Mode, ReceiverState, StatusFlag


@dataclass(frozen=True)
class ReceiverConfig:
    """The firmware's own configuration (``omni_rx_config_t``)."""

    wheels: int
    base_id: int = 0x100
    accel_step_lsb: int = 40
    rate_mhz: int = 1_000_000
    scale_radps_per_lsb: float = 0.01
    modes: Mode = Mode.LIVE | Mode.BUFFERED
    boot_id: int = 0  # drawn at boot (hardware RNG, ADC noise, a counter in backup RAM): 0..65535

    def __post_init__(self) -> None:
        check_int("wheels", self.wheels, 1, MAX_WHEELS)
        check_base_id(self.base_id)
        check_int("accel_step_lsb", self.accel_step_lsb, 1, 0xFFFF)
        check_int("rate_mhz", self.rate_mhz, 1, 0xFFFFFFFF)
        check_int("modes", int(self.modes), 1, 7)
        check_int("boot_id", self.boot_id, 0, 0xFFFF)

    @property
    def scale_bits(self) -> int:
        """The scale as its IEEE-754 binary32 bit pattern (what the wire and the C compare)."""
        return struct.unpack("<I", struct.pack("<f", self.scale_radps_per_lsb))[0]


def ms_ticks(ms: int, rate_mhz: int) -> int:
    """Ticks in ``ms`` milliseconds at ``rate_mhz``, rounded down, at least 1."""
    return max(1, ms * rate_mhz // 1_000_000)


@dataclass
class Counters:
    """``omni_rx_counters_t``: the first eight are the receive side's, the next fourteen the tick's
    (``stale``: live rows not ahead of the last applied seq; ``slot_busy``: ring slots the receive
    side was rewriting at their tick), then the segments mode's four."""

    crc: int = 0
    missing: int = 0
    bad_frame: int = 0
    serial: int = 0
    wrong_count: int = 0
    rejected_rows: int = 0
    overflow: int = 0
    queued: int = 0
    applied: int = 0
    seq_gaps: int = 0
    duplicates: int = 0
    overwritten: int = 0
    ignored: int = 0
    watchdog_trips: int = 0
    ramp_ticks: int = 0
    holes: int = 0
    underruns: int = 0
    stops: int = 0
    emergencies: int = 0
    config_errors: int = 0
    stale: int = 0
    slot_busy: int = 0
    queued_pieces: int = 0    # segments, receive side: pieces stored in a ring
    rejected_pieces: int = 0  # receive side: pieces refused (mode, wheel, window, shape)
    broken_pieces: int = 0    # receive side: CAN pieces whose fragments were lost or out of order
    skipped_pieces: int = 0   # tick: pieces never played (late, or passed over for the next one)

    def values(self) -> tuple[int, ...]:
        return tuple(getattr(self, f.name) for f in fields(self))


COUNTER_NAMES = tuple(f.name for f in fields(Counters))


@dataclass(frozen=True)
class Row:
    seq: int
    flags: int
    wheel_lsb: tuple[int, ...]


@dataclass(frozen=True)
class Snapshot:
    """``omni_rx_output_t``: what the last tick published."""

    ticks: int
    state: ReceiverState
    mode: Mode
    status: StatusFlag
    playing: bool
    seq: int
    play: int
    level: int
    session: int
    wheel_lsb: tuple[int, ...]
    counters: tuple[int, ...] = field(default=())

    def counter(self, name: str) -> int:
        return self.counters[COUNTER_NAMES.index(name)]
