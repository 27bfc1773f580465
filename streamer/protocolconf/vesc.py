"""The ``vesc`` protocol's name and ``[stream.vesc]`` config (VESC CAN): defaults and parser.

The adapter (``streamer.protocols.vesc:VescAdapter``) is imported only to stream.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..tomltable import TomlTable
from .common import ProtocolEntry, can_bitrate

NAME = "vesc"


@dataclass(frozen=True)
class VescConfig:
    """``[stream.vesc]``: VESC CAN (streamer/protocols/CONTROLLERS.md)."""

    controller_ids: tuple[int, ...] = ()    # default: wheel i -> controller i
    pole_pairs: int = 7
    end_state: str = "release"              # release | brake | none
    brake_current_a: float = 0.0            # for end_state = "brake" (required there)
    bitrate: int = 500_000                  # assumed when the bus does not report its bit rate
    status_rate_hz: float = 50.0            # CAN_PACKET_STATUS per controller (counted in the load)
    listen: bool = False                    # read STATUS back: tracking error


def parse(t: TomlTable) -> VescConfig:
    """Read ``[stream.vesc]``; raises MissionError naming the key and the fix."""
    d = VescConfig()  # the defaults
    end_state = t.choice("end_state", ("release", "brake", "none"), d.end_state)
    brake_a = t.number("brake_current_a", d.brake_current_a, nonneg=True, unit="A")
    if end_state == "brake" and brake_a <= 0:
        raise t.error("brake_current_a", 'must be > 0 with end_state = "brake"',
                      fix="set brake_current_a = the braking current in A, e.g. 5.0")
    cfg = VescConfig(controller_ids=t.int_list("controller_ids", lo=0, hi=255),
                     pole_pairs=t.integer("pole_pairs", d.pole_pairs, lo=1, hi=100),
                     end_state=end_state, brake_current_a=brake_a,
                     bitrate=can_bitrate(t, d.bitrate),
                     status_rate_hz=t.number("status_rate_hz", d.status_rate_hz, nonneg=True, unit="Hz"),
                     listen=t.boolean("listen", d.listen))
    t.finish()
    return cfg


ENTRY = ProtocolEntry(NAME, "streamer.protocols.vesc:VescAdapter", parse)
