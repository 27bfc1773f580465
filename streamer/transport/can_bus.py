"""CAN backend: any python-can interface through ``can.Bus(...)``.

Only the options a person gave are passed on, so python-can's own configuration
(``~/.canrc``, ``CAN_INTERFACE`` / ``CAN_CHANNEL`` / ``CAN_BITRATE``) fills the
rest with no code of ours.  The ``--log`` of what was sent is written by
``streamer.sentlog`` from the loop's records, not here.
"""

from __future__ import annotations

from typing import Any, Sequence

from ..errors import InputError
from .base import Transport

DEFAULT_SEND_TIMEOUT_S = 0.05  # bounded: a refusing bus becomes an error, never a hang


def _configured_interface(can: Any) -> str | None:
    """The interface python-can's own configuration (env, ~/.canrc) would choose, if any."""
    try:
        return can.util.load_config().get("interface")
    except can.CanInterfaceNotImplementedError:  # what python-can raises when none is named
        return None
    except Exception:  # a broken config file: let can.Bus report it when opening
        return "configured"


def _import_can() -> Any:
    import can  # lazily: importing streamer.transport needs no driver
    return can


class CanTransport(Transport):
    """A python-can bus.  Frames are ``can.Message`` objects."""

    kind = "can"

    def __init__(self, *, interface: str | None = None, channel: str | None = None,
                 bitrate: int | None = None, send_timeout_s: float = DEFAULT_SEND_TIMEOUT_S, **bus_kwargs: Any) -> None:
        """Describe a bus; nothing is opened until :meth:`open`.

        Raises :class:`InputError` for an interface python-can does not know.
        """
        can = _import_can()
        if interface is not None and interface not in can.VALID_INTERFACES:
            raise InputError(f"unknown python-can interface {interface!r}", option="interface",
                             fix="use one of " + ", ".join(sorted(can.VALID_INTERFACES)))
        self._kwargs = {k: v for k, v in (("interface", interface), ("channel", channel),
                                          ("bitrate", bitrate)) if v is not None}
        self._kwargs.update(bus_kwargs)
        self.send_timeout_s = send_timeout_s
        if "interface" not in self._kwargs and not _configured_interface(can):
            raise InputError("no CAN interface given, and python-can's configuration names none",
                             option="interface",
                             fix="give {interface} socketcan {channel} can0 (or set CAN_INTERFACE / "
                                 "~/.canrc), or use {serial} URL or {dry_run}")
        where = "/".join(str(self._kwargs[k]) for k in ("interface", "channel") if k in self._kwargs)
        super().__init__(description=f"CAN {where or '(python-can configuration)'}")
        self._bus: Any = None

    @property
    def bus(self) -> Any:
        """The open ``can.BusABC`` (for receivers sharing a virtual channel)."""
        return self._bus

    @property
    def bitrate(self) -> int | None:
        """Bit rate given on the command line or by python-can's configuration, if any."""
        value = self._kwargs.get("bitrate")
        if value is None:
            value = getattr(self._bus, "bitrate", None) or _configured_bitrate()
        return int(value) if value else None

    def _open(self) -> None:
        can = _import_can()
        self._bus = can.Bus(**self._kwargs)
        where = getattr(self._bus, "channel_info", "")
        if where and "interface" not in self._kwargs:
            self.description = f"CAN {where}"

    def _send_tick(self, frames: Sequence[Any]) -> None:
        bus, timeout_s = self._bus, self.send_timeout_s
        for msg in frames:
            bus.send(msg, timeout_s)

    def _close(self) -> None:
        self._bus.shutdown()


def _configured_bitrate() -> int | None:
    try:
        return _import_can().util.load_config().get("bitrate")
    except Exception:  # an unreadable ~/.canrc only costs us the load estimate
        return None
