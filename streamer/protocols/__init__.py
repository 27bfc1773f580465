"""Protocol adapters: per-protocol precomputation of every frame the loop sends.

One module per protocol (``native``, ``odrive``, ``vesc``, ``cia402``: its adapter, and the
config and parser of its ``[stream.<name>]`` table), each named by one line of the registry
:data:`streamer.protocolconf.PROTOCOLS`; ``adapter_class(name)`` returns the adapter of a
protocol name (CONTROLLERS.md), importing its module only then, so a protocol's dependencies
are only needed when it is used.
"""

from __future__ import annotations

from ..protocolconf import protocol_entry
from .base import ProtocolAdapter, Tick


def adapter_class(name: str) -> type[ProtocolAdapter]:
    """The adapter class for protocol ``name``.  Raises :class:`InputError` if there is none."""
    cls: type[ProtocolAdapter] = protocol_entry(name).adapter_class()
    return cls


__all__ = ["ProtocolAdapter", "Tick", "adapter_class"]
