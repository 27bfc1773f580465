"""What every protocol's entry shares: the registry record and the ``[stream.<name>]`` helpers."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

from ..tomltable import TomlTable

CAN_BITRATE_RANGE = (10_000, 1_000_000)  # classic CAN
MAX_STATE_DELAY_S = 10.0


@dataclass(frozen=True)
class ProtocolEntry:
    """A protocol a mission may name in ``[stream] protocol``.

    ``adapter`` is ``"module:Class"`` of its adapter, imported only to stream
    (so parsing a mission never loads the real-time layer); ``parse`` reads its
    ``[stream.<name>]`` table into its config (``None``: the protocol has none).
    """

    name: str
    adapter: str
    parse: Callable[[TomlTable], Any] | None = None


def can_bitrate(t: TomlTable, default: int) -> int:
    return t.integer("bitrate", default, lo=CAN_BITRATE_RANGE[0], hi=CAN_BITRATE_RANGE[1])


def delay_s(t: TomlTable, key: str, default: float) -> float:
    value = t.number(key, default, nonneg=True, unit="s")
    if value > MAX_STATE_DELAY_S:
        raise t.error(key, f"must be at most {MAX_STATE_DELAY_S:g} s, not {value:g}",
                      fix="use a delay such as 0.05")
    return value
