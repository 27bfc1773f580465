"""The ``native`` protocol's name (firmware_protocol frames; it has no ``[stream.native]`` table)."""

from __future__ import annotations

from .common import ProtocolEntry

NAME = "native"

ENTRY = ProtocolEntry(NAME, "streamer.protocols.native:NativeAdapter")
