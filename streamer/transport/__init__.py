"""Transports: the only layer that touches hardware.

``Transport`` is the base class; ``CanTransport`` (python-can, any interface)
and ``SerialTransport`` (pyserial, any URL) are the backends.  Drivers import
lazily, so ``import streamer.transport`` needs neither python-can nor pyserial
to be working.
"""

from .base import Transport
from .can_bus import CanTransport
from .serial_port import SerialTransport

__all__ = ["Transport", "CanTransport", "SerialTransport"]
