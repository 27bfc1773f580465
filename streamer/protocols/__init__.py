"""Protocol adapters: per-protocol precomputation of every frame the loop sends.

``adapter_class(name)`` returns the adapter for a protocol name of the mission's
``[stream] protocol`` (CONTROLLERS.md), as listed by :data:`streamer.protocolconf.PROTOCOLS`;
adapters import lazily so a protocol's
dependencies are only needed when it is used.
"""

from __future__ import annotations

import importlib

from ..errors import InputError
from ..protocolconf import PROTOCOLS
from .base import ProtocolAdapter, Tick

# name -> "module:Class", from the one registry of protocol names
ADAPTERS: dict[str, str] = {name: entry.adapter for name, entry in PROTOCOLS.items()}


def adapter_class(name: str) -> type[ProtocolAdapter]:
    """The adapter class for protocol ``name``.  Raises :class:`InputError` if there is none."""
    if name not in ADAPTERS:
        raise InputError(f"protocol {name!r} is not available in this version",
                         option="protocol", fix="use one of " + ", ".join(sorted(ADAPTERS)))
    module_name, _, class_name = ADAPTERS[name].partition(":")
    return getattr(importlib.import_module(module_name), class_name)


__all__ = ["ADAPTERS", "ProtocolAdapter", "Tick", "adapter_class"]
