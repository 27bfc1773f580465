"""CAN backend: any python-can interface through ``can.Bus(...)``.

Only the options a person gave are passed on, so python-can's own configuration
(``~/.canrc``, ``CAN_INTERFACE`` / ``CAN_CHANNEL`` / ``CAN_BITRATE``) fills the
rest with no code of ours.  The ``--log`` of what was sent is written by
``streamer.sentlog`` from the loop's records, not here.
"""

from __future__ import annotations

import errno
import logging
import select
import socket
import struct
import time
from typing import Any, Sequence

from ..errors import InputError
from .base import Transport

DEFAULT_SEND_TIMEOUT_S = 0.05  # bounded: a refusing bus becomes an error, never a hang
_RECORD_HEAD = struct.Struct("=IB")  # struct can_frame: u32 can_id (host order), u8 len
_CAN_EFF_FLAG, _CAN_RTR_FLAG, _CAN_EFF_MASK = 0x80000000, 0x40000000, 0x1FFFFFFF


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
    """A python-can bus.

    A frame is a ``can.Message`` or the 16 bytes of a Linux ``struct can_frame``
    (``bytes`` / ``memoryview``, as the native protocol precomputes them).  On
    python-can's socketcan bus bound to one channel, records are written as they are
    with the bus's own socket (python-can's ``send`` packs the same struct); on any
    other interface a record becomes a ``can.Message`` when it is sent.
    """

    kind = "can"

    def __init__(self, *, interface: str | None = None, channel: str | None = None,
                 bitrate: int | None = None,
                 send_timeout_s: float = DEFAULT_SEND_TIMEOUT_S, **bus_kwargs: Any) -> None:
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
        self._raw_socket: Any = None

    @property
    def bus(self) -> Any:
        """The open ``can.BusABC`` (for receivers sharing a virtual channel)."""
        return self._bus

    @property
    def writes_records(self) -> bool:
        """True when raw ``struct can_frame`` records go out as they are (python-can socketcan)."""
        return self._raw_socket is not None

    @property
    def bitrate(self) -> int | None:
        """Bit rate given on the command line or by python-can's configuration, if any."""
        value = self._kwargs.get("bitrate")
        if value is None:
            value = getattr(self._bus, "bitrate", None) or _configured_bitrate()
        return int(value) if value else None

    def _open_fix(self, err: BaseException) -> str:
        channel = self._kwargs.get("channel")
        if _is_socketcan_missing(self._kwargs, err):
            return ""  # _describe_error says how to get it
        if self._kwargs.get("interface") == "socketcan":
            return (f"`ip link show {channel or 'can0'}` must list the interface, up (for a "
                    "virtual one: sudo tools/setup-vcan)")
        return "check {interface} and {channel}, that the adapter is connected and not in use"

    def _describe_error(self, err: BaseException) -> str:
        """Opening a missing SocketCAN interface says which one and how to get it."""
        if not self.is_open and _is_socketcan_missing(self._kwargs, err):
            return _socketcan_missing(str(self._kwargs.get("channel", "can0")), int(getattr(err, "errno", 0) or 0))
        return super()._describe_error(err)

    def _open(self) -> None:
        can = _import_can()
        quiet_library_logs()
        self._bus = can.Bus(**self._kwargs)
        self._raw_socket = _raw_socket_of(self._bus)
        where = getattr(self._bus, "channel_info", "")
        if where and "interface" not in self._kwargs:
            self.description = f"CAN {where}"

    def _send_tick(self, frames: Sequence[Any]) -> None:
        bus, timeout_s, sock = self._bus, self.send_timeout_s, self._raw_socket
        for frame in frames:
            if not isinstance(frame, (bytes, memoryview)):
                bus.send(frame, timeout_s)
            elif sock is not None:
                _send_record(sock, frame, timeout_s)
            else:
                bus.send(message_from_record(frame), timeout_s)

    def receive_only(self, can_ids: Sequence[int]) -> None:
        """python-can filters (SocketCAN: in the kernel, so a busy bus's other traffic never
        fills this socket's receive queue; other interfaces: in python-can)."""
        self._bus.set_filters([{"can_id": int(i), "can_mask": 0x7FF, "extended": False}
                               for i in can_ids])

    def _receive(self, timeout_s: float) -> Any:
        return self._bus.recv(timeout_s)

    def _close(self) -> None:
        self._bus.shutdown()


def _is_socketcan_missing(kwargs: dict, err: BaseException) -> bool:
    return (kwargs.get("interface") == "socketcan" and isinstance(err, OSError)
            and err.errno in (errno.EAFNOSUPPORT, errno.ENODEV))


def _socketcan_missing(channel: str, code: int) -> str:
    """One line for a SocketCAN interface that cannot exist here or does not exist yet."""
    fix = (f"sudo tools/setup-vcan {channel}" if channel.startswith("vcan")
           else f"sudo ip link set {channel} up type can bitrate 1000000")
    if code == errno.EAFNOSUPPORT:
        return (f"this kernel has no SocketCAN (AF_CAN, errno {code}), so no {channel} (fix: on a "
                f"host with CAN run {fix}; here: --dry-run without --interface, or tools/vcan-vm "
                "run -- CMD)")
    return f"no SocketCAN interface {channel} (errno {code}) (fix: {fix})"


def quiet_library_logs() -> None:
    """python-can logs open failures as well as raising them; with no logging set up, Python would
    print that record as a second line, so give its logger a handler (the error says it all)."""
    log = logging.getLogger("can")
    if not log.hasHandlers():
        log.addHandler(logging.NullHandler())


def message_from_record(record: bytes | memoryview) -> Any:
    """A 16-byte ``struct can_frame`` (host byte order) as a ``can.Message``."""
    can = _import_can()
    can_id, length = _RECORD_HEAD.unpack_from(record)
    return can.Message(arbitration_id=can_id & _CAN_EFF_MASK,
                       is_extended_id=bool(can_id & _CAN_EFF_FLAG),
                       is_remote_frame=bool(can_id & _CAN_RTR_FLAG),
                       data=bytes(record[8:8 + length]), check=False)


def _raw_socket_of(bus: Any) -> Any:
    """The CAN_RAW socket of python-can's socketcan bus bound to one channel, else None."""
    try:
        from can.interfaces.socketcan import SocketcanBus
    except ImportError:  # not Linux
        return None
    if isinstance(bus, SocketcanBus) and bus.channel:
        return bus.socket
    return None


def _send_record(sock: Any, record: bytes | memoryview, timeout_s: float) -> None:
    """Write one record; wait up to ``timeout_s`` for room in the socket's buffer.

    A full device queue is ENOBUFS at once (as python-can reports it); a full socket
    buffer waits for writability, bounded, like python-can's ``send``.
    """
    can = _import_can()
    deadline_s = time.monotonic() + timeout_s
    while True:
        try:
            if sock.send(record, socket.MSG_DONTWAIT) == len(record):
                return
            raise can.CanOperationError("Failed to transmit: short write")
        except BlockingIOError:
            left_s = deadline_s - time.monotonic()
            if left_s <= 0 or not select.select([], [sock], [], left_s)[1]:
                raise can.CanOperationError("Transmit buffer full") from None
        except OSError as err:
            raise can.CanOperationError(f"Failed to transmit: {err.strerror}", err.errno) from err


def _configured_bitrate() -> int | None:
    try:
        return _import_can().util.load_config().get("bitrate")
    except Exception:  # an unreadable ~/.canrc only costs us the load estimate
        return None
