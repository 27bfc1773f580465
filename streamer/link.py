"""Where a stream goes: the link options, the transport they open, and what a faster link would be.

A python-can bus (any interface), a pyserial URL, or a dry run's bus: python-can's
``virtual`` by default, or socketcan (e.g. vcan0), the buses on which a second bus
object of this process receives what the first sends, so the simulated base can sit
on them.  Options that contradict each other are bad input before anything opens.
"""

from __future__ import annotations

import os
import uuid
from dataclasses import dataclass

import firmware_protocol as fp

from .errors import InputError
from .transport import CanTransport, SerialTransport, Transport
from .transport.serial_port import DEFAULT_BAUD

DRY_RUN_BITRATE = fp.DEFAULT_CAN_BITRATE  # the load a dry run reports is for a 1 Mbit/s bus
DRY_RUN_INTERFACES = ("virtual", "socketcan")
MAX_CLASSIC_CAN_BITRATE = 1_000_000


@dataclass(frozen=True)
class LinkOptions:
    """Where to send: a python-can bus, a pyserial URL, or the dry run's bus (virtual, or
    ``interface``/``channel`` when given, e.g. socketcan on vcan0)."""

    interface: str | None = None
    channel: str | None = None
    bitrate: int | None = None
    serial_url: str | None = None
    baud: int = DEFAULT_BAUD
    log_path: str | None = None
    dry_run: bool = False
    send_timeout_s: float = 0.05

    def check(self) -> None:
        """Raises :class:`InputError` for options that contradict each other."""
        for name, value in (("baud", self.baud), ("bitrate", self.bitrate)):
            if value is not None and value <= 0:
                raise InputError(f"must be > 0, not {value}", option=name,
                                 fix="give the line rate in bit/s, e.g. 1000000")
        if self.bitrate is not None and self.bitrate > MAX_CLASSIC_CAN_BITRATE:
            raise InputError(f"{self.bitrate} bit/s is above the 1 Mbit/s of classic CAN",
                             option="bitrate",
                             fix="use 1000000 or less (125000, 250000, 500000, 1000000)")
        can_given = [f"{{{n}}}" for n in ("interface", "channel", "bitrate") if getattr(self, n)]
        if self.dry_run:
            self._check_dry_run(can_given)
        if self.serial_url and can_given:
            raise InputError("a stream goes to a CAN bus or a serial port, not both",
                             source=" ".join(can_given + ["{serial}"]), fix="keep one of them")
        if self.serial_url and self.log_path:
            raise InputError("{log} records CAN frames", option="log",
                             fix="for a serial trace use a spy:// URL ({serial} spy:///dev/ttyACM0)")

    def _check_dry_run(self, can_given: list[str]) -> None:
        """A dry run's simulated base must receive this process's frames: virtual or socketcan."""
        if self.serial_url or self.bitrate:
            raise InputError("{dry_run} streams to a simulated base on a CAN bus of this machine",
                             source=" ".join(can_given + (["{serial}"] if self.serial_url else [])),
                             fix="drop these options ({interface} socketcan {channel} vcan0 puts "
                                 "the simulated base on vcan0), or drop {dry_run}")
        if bool(self.interface) != bool(self.channel):
            raise InputError("{dry_run} on a bus needs both {interface} and {channel}",
                             source=" ".join(can_given),
                             fix="give both (e.g. {interface} socketcan {channel} vcan0), or neither "
                                 "for python-can's virtual bus")
        if self.interface and self.interface not in DRY_RUN_INTERFACES:
            raise InputError(f"the simulated base cannot share a {self.interface!r} bus with this "
                             "process", option="interface",
                             fix="use {interface} socketcan (e.g. vcan0) or virtual with {dry_run}")


def dry_run_interface(link: LinkOptions) -> str:
    """The python-can interface a dry run streams on and its simulated base listens to."""
    return link.interface or "virtual"


def open_transport(link: LinkOptions) -> tuple[Transport, str | None]:
    """The transport (not yet open) and, for a dry run, the simulated base's channel name."""
    link.check()
    if link.dry_run:
        channel = link.channel or f"omnistream-dry-run-{os.getpid()}-{uuid.uuid4().hex[:8]}"
        return CanTransport(interface=dry_run_interface(link), channel=channel,
                            send_timeout_s=link.send_timeout_s), channel
    if link.serial_url:
        return SerialTransport(link.serial_url, baud=link.baud,
                               write_timeout_s=link.send_timeout_s), None
    return CanTransport(interface=link.interface, channel=link.channel, bitrate=link.bitrate,
                        send_timeout_s=link.send_timeout_s), None


def link_fix(transport: Transport, bitrate: int | None, dry_run: bool) -> str | None:
    """The faster link a user could choose, if there is one."""
    if dry_run:
        return None
    if transport.kind == "serial":
        return "a higher baud rate (--baud)"
    if not bitrate or bitrate < MAX_CLASSIC_CAN_BITRATE:
        return f"a higher bit rate (--bitrate {MAX_CLASSIC_CAN_BITRATE})"
    return None
