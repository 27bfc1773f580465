"""The protocols a mission may name: one registry line each, the protocol in its own module.

Adding a protocol is a module ``streamer/protocols/<name>.py`` (its adapter, and the
config and parser of its ``[stream.<name>]`` table if it has one) and one line of
:data:`PROTOCOLS`.  The mission parser, the table file, the id checks, the command
line's help, the session (handshake, dry run, miss policy) and the feedback read-back
read what they need here; a protocol's module is imported only when it is used.
"""

from __future__ import annotations

from typing import Any

from ..errors import InputError
from .common import ProtocolEntry

_P = "streamer.protocols."

# name -> entry, in the order messages list them
PROTOCOLS: dict[str, ProtocolEntry] = {e.name: e for e in (
    ProtocolEntry("native", _P + "native", "NativeAdapter", transports=("can", "serial"),
                  native_receiver=True, feedback="feedback_source"),
    ProtocolEntry("odrive", _P + "odrive", "OdriveAdapter", "OdriveConfig", "parse",
                  ids_key="node_ids", feedback="feedback_source"),
    ProtocolEntry("vesc", _P + "vesc", "VescAdapter", "VescConfig", "parse",
                  ids_key="controller_ids", feedback="feedback_source"),
    ProtocolEntry("canopen", _P + "cia402", "CanopenAdapter", "CanopenConfig", "parse",
                  ids_key="node_ids", first_id=1, feedback="feedback_source"),
)}


def protocol_entry(name: str, option: str = "protocol") -> ProtocolEntry:
    """The entry of ``name``.  Raises :class:`InputError` (exit 2) naming the known ones."""
    try:
        return PROTOCOLS[name]
    except KeyError:
        raise InputError(f"protocol {name!r} is not available in this version", option=option,
                         fix="use one of " + ", ".join(sorted(PROTOCOLS))) from None


def protocol_config(protocol: str, config: Any) -> Any:
    """``config`` when it is ``protocol``'s config, else that protocol's defaults (None: it has
    no ``[stream.<name>]`` table)."""
    cls = protocol_entry(protocol).config_class()
    if cls is None:
        return None
    return config if isinstance(config, cls) else cls()


def names_help() -> str:
    """``native | odrive | vesc | canopen``: the protocols, for a help text."""
    return " | ".join(PROTOCOLS)


__all__ = ["PROTOCOLS", "ProtocolEntry", "names_help", "protocol_config", "protocol_entry"]
