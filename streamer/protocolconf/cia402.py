"""The ``canopen`` protocol's name and ``[stream.canopen]`` config (CiA 402 velocity over
CANopen): defaults and parser.

The adapter (``streamer.protocols.cia402:CanopenAdapter``) is imported only to stream.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..tomltable import TomlTable
from .common import ProtocolEntry, can_bitrate, delay_s

NAME = "canopen"


@dataclass(frozen=True)
class CanopenConfig:
    """``[stream.canopen]``: CiA 402 velocity over CANopen (streamer/protocols/CONTROLLERS.md)."""

    node_ids: tuple[int, ...] = ()          # default: wheel i -> node i + 1
    velocity_unit: str = "rpm"              # rpm | counts_per_s
    counts_per_rev: int = 4096
    rpdo_cob_id_base: int = 0x200
    sync_id: int = 0x080
    operation_mode: str = "csv"             # csv (9) | pv (3) | none: 0x6060 written at the start
    end_state: str = "quick_stop"           # quick_stop | disable | none
    state_delay_s: float = 0.02             # ticks between controlword steps
    heartbeat_node_id: int = 0              # our heartbeat producer id (0: no heartbeat)
    heartbeat_period_s: float = 0.05
    bitrate: int = 500_000                  # assumed when the bus does not report its bit rate


def parse(t: TomlTable) -> CanopenConfig:
    """Read ``[stream.canopen]``; raises MissionError naming the key and the fix."""
    d = CanopenConfig()  # the defaults
    period_s = t.number("heartbeat_period_s", d.heartbeat_period_s, positive=True, unit="s")
    cfg = CanopenConfig(node_ids=t.int_list("node_ids", lo=1, hi=127),
                        velocity_unit=t.choice("velocity_unit", ("rpm", "counts_per_s"), d.velocity_unit),
                        counts_per_rev=t.integer("counts_per_rev", d.counts_per_rev, lo=1, hi=2**24),
                        rpdo_cob_id_base=t.integer("rpdo_cob_id_base", d.rpdo_cob_id_base, lo=0x180, hi=0x57F),
                        sync_id=t.integer("sync_id", d.sync_id, lo=0x001, hi=0x7FF),
                        operation_mode=t.choice("operation_mode", ("csv", "pv", "none"), d.operation_mode),
                        end_state=t.choice("end_state", ("quick_stop", "disable", "none"), d.end_state),
                        state_delay_s=delay_s(t, "state_delay_s", d.state_delay_s),
                        heartbeat_node_id=t.integer("heartbeat_node_id", d.heartbeat_node_id, lo=0,
                                                    hi=127),
                        heartbeat_period_s=period_s,
                        bitrate=can_bitrate(t, d.bitrate))
    t.finish()
    return cfg


ENTRY = ProtocolEntry(NAME, "streamer.protocols.cia402:CanopenAdapter", parse)
