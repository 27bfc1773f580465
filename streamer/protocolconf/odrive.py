"""The ``odrive`` protocol's name and ``[stream.odrive]`` config (ODrive CANSimple): defaults and parser.

The adapter (``streamer.protocols.odrive:OdriveAdapter``) is imported only to stream.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..tomltable import TomlTable
from .common import ProtocolEntry, can_bitrate, delay_s

NAME = "odrive"


@dataclass(frozen=True)
class OdriveConfig:
    """``[stream.odrive]``: ODrive CANSimple (streamer/protocols/CONTROLLERS.md)."""

    node_ids: tuple[int, ...] = ()          # default: wheel i -> node i
    start_state: str = "closed_loop"        # closed_loop | none
    end_state: str = "idle"                 # idle | none
    set_controller_mode: bool = True        # velocity control + passthrough input at the start
    state_delay_s: float = 0.05             # zero-velocity ticks after the state request
    bitrate: int = 250_000                  # assumed when the bus does not report its bit rate
    heartbeat_rate_hz: float = 10.0         # per axis, sent by the ODrive (counted in the load)
    encoder_rate_hz: float = 100.0          # Get_Encoder_Estimates per axis (counted in the load)
    listen: bool = False                    # read them back: tracking error, axis errors


def parse(t: TomlTable) -> OdriveConfig:
    """Read ``[stream.odrive]``; raises MissionError naming the key and the fix."""
    d = OdriveConfig()  # the defaults
    cfg = OdriveConfig(node_ids=t.int_list("node_ids", lo=0, hi=63),
                       start_state=t.choice("start_state", ("closed_loop", "none"), d.start_state),
                       end_state=t.choice("end_state", ("idle", "none"), d.end_state),
                       set_controller_mode=t.boolean("set_controller_mode", d.set_controller_mode),
                       state_delay_s=delay_s(t, "state_delay_s", d.state_delay_s),
                       bitrate=can_bitrate(t, d.bitrate),
                       heartbeat_rate_hz=t.number("heartbeat_rate_hz", d.heartbeat_rate_hz, nonneg=True,
                                                  unit="Hz"),
                       encoder_rate_hz=t.number("encoder_rate_hz", d.encoder_rate_hz, nonneg=True, unit="Hz"),
                       listen=t.boolean("listen", d.listen))
    t.finish()
    return cfg


ENTRY = ProtocolEntry(NAME, "streamer.protocols.odrive:OdriveAdapter", parse)
