"""What every protocol's registry entry shares: the entry itself and the ``[stream.<name>]`` helpers.

An entry names the protocol's module and what it holds (by attribute name, imported on
first use: parsing a mission never loads a protocol it does not name, nor the real-time
layer), and says what the rest of the program needs to know without importing it.
"""

from __future__ import annotations

import importlib
from dataclasses import dataclass
from typing import Any

from ..tomltable import TomlTable

CAN_BITRATE_RANGE = (10_000, 1_000_000)  # classic CAN
MAX_STATE_DELAY_S = 10.0
MAX_FEEDBACK_RATE_HZ = 10_000.0  # controller feedback frames per second and controller


@dataclass(frozen=True)
class ProtocolEntry:
    """A protocol a mission may name in ``[stream] protocol``: one line of the registry.

    ``module`` holds the protocol (``streamer/protocols/<name>.py``); ``adapter`` is its
    :class:`~streamer.protocols.base.ProtocolAdapter`, ``config`` the frozen dataclass of its
    ``[stream.<name>]`` table and ``parse`` the function reading that table into it (both None:
    the protocol has no table); ``ids_key`` the key of that table listing one controller id per
    wheel (wheel i defaults to ``first_id + i``); ``transports`` the links it runs on;
    ``native_receiver``: its frames are the native receiver's (``firmware_protocol``): the CONFIG
    handshake, STATUS, buffered playback, the watchdog's rate rule and the dry run's simulated
    base apply; ``feedback`` the function turning the stream's adapter into the
    :class:`~streamer.feedback.readers.FeedbackSource` of what the controllers report about
    their speed (its reader, read off the real-time loop by :mod:`streamer.feedback.recorder`),
    None where nothing is read back.
    """

    name: str
    module: str
    adapter: str
    config: str | None = None
    parse: str | None = None
    ids_key: str | None = None
    first_id: int = 0
    transports: tuple[str, ...] = ("can",)
    native_receiver: bool = False
    feedback: str | None = None

    def _get(self, attribute: str) -> Any:
        return getattr(importlib.import_module(self.module), attribute)

    def adapter_class(self) -> Any:
        """The adapter class (imports the protocol's module)."""
        return self._get(self.adapter)

    def config_class(self) -> Any:
        """The ``[stream.<name>]`` config class, or None when the protocol has no table."""
        return None if self.config is None else self._get(self.config)

    def default_config(self) -> Any:
        """The config of a mission without a ``[stream.<name>]`` table (None: no table)."""
        cls = self.config_class()
        return None if cls is None else cls()

    def parse_table(self, table: TomlTable) -> Any:
        """Read ``[stream.<name>]`` into the config; raises MissionError naming the key."""
        assert self.parse is not None
        return self._get(self.parse)(table)

    def feedback_source(self, adapter: Any) -> Any:
        """The FeedbackSource of the controllers' speed for ``adapter``, or None (nothing read
        back)."""
        return None if self.feedback is None else self._get(self.feedback)(adapter)


def can_bitrate(t: TomlTable, default: int) -> int:
    return t.integer("bitrate", default, lo=CAN_BITRATE_RANGE[0], hi=CAN_BITRATE_RANGE[1])


def delay_s(t: TomlTable, key: str, default: float) -> float:
    value = t.number(key, default, nonneg=True, unit="s")
    if value > MAX_STATE_DELAY_S:
        raise t.error(key, f"must be at most {MAX_STATE_DELAY_S:g} s, not {value:g}",
                      fix="use a delay such as 0.05")
    return value
