"""The protocols a mission may name: one registry of names and ``[stream.<name>]`` configs.

Each protocol's module here owns its name, its config (defaults) and the parser
of its ``[stream.<name>]`` table.  :mod:`streamer.mission` reads ``[stream]``
through :data:`PROTOCOLS`; :func:`streamer.protocols.adapter_class` finds the
adapter through it.  Nothing here imports the real-time or transport layers.
"""

from __future__ import annotations

from . import cia402, native, odrive, vesc
from .cia402 import CanopenConfig
from .common import ProtocolEntry
from .odrive import OdriveConfig
from .vesc import VescConfig

# name -> entry, in the order error messages list them
PROTOCOLS: dict[str, ProtocolEntry] = {m.ENTRY.name: m.ENTRY for m in (native, odrive, vesc, cia402)}

__all__ = ["PROTOCOLS", "CanopenConfig", "OdriveConfig", "ProtocolEntry", "VescConfig"]
