"""Protocol adapters: per-protocol precomputation of every frame the loop sends.

``adapter_class(name)`` returns the adapter for a protocol name of the mission's
``[stream] protocol`` (CONTROLLERS.md); adapters import lazily so a protocol's
dependencies are only needed when it is used.
"""

from __future__ import annotations

import importlib

from ..errors import InputError
from .base import ProtocolAdapter, Tick

# name -> "module:Class"
ADAPTERS: dict[str, str] = {
    "native": "streamer.protocols.native:NativeAdapter",
    "odrive": "streamer.protocols.odrive:OdriveAdapter",
    "vesc": "streamer.protocols.vesc:VescAdapter",
    "canopen": "streamer.protocols.cia402:CanopenAdapter",  # module name: the package is `canopen`
}


def adapter_class(name: str) -> type[ProtocolAdapter]:
    """The adapter class for protocol ``name``.  Raises :class:`InputError` if there is none."""
    if name not in ADAPTERS:
        raise InputError(f"protocol {name!r} is not available in this version",
                         option="protocol", fix="use one of " + ", ".join(sorted(ADAPTERS)))
    module_name, _, class_name = ADAPTERS[name].partition(":")
    return getattr(importlib.import_module(module_name), class_name)


__all__ = ["ADAPTERS", "ProtocolAdapter", "Tick", "adapter_class"]
