"""A TOML table being read for a mission: typed getters that raise one-line MissionErrors.

Every getter records the key it read, so :meth:`TomlTable.finish` can refuse the
keys nobody read (a typo never becomes a silent default).  Used by
:mod:`streamer.mission` and by each protocol's ``[stream.<name>]`` parser
(:mod:`streamer.protocolconf`).
"""

from __future__ import annotations

import math
from typing import Any, Literal, Mapping, overload

from .errors import MissionError


class TomlTable:
    """A TOML table being read: tracks the keys used so leftovers are errors."""

    def __init__(self, source: str, name: str, data: Any) -> None:
        if not isinstance(data, dict):
            raise MissionError("must be a table", source=source, field=name,
                               fix=f"write it as [{name}] with key = value lines")
        self.source, self.name, self.data = source, name, data
        self.used: set[str] = set()

    def _field(self, key: str) -> str:
        return f"{self.name}.{key}" if self.name else key

    def error(self, key: str, message: str, fix: str) -> MissionError:
        return MissionError(message, source=self.source, field=self._field(key), fix=fix)

    def has(self, key: str) -> bool:
        return key in self.data

    def raw(self, key: str, default: Any = None, required: bool = False) -> Any:
        self.used.add(key)
        if key not in self.data:
            if required:
                raise self.error(key, "is missing", f"add {key} = ... to [{self.name}]"
                                 if self.name else f"add {key} = ...")
            return default
        return self.data[key]

    @overload
    def number(self, key: str, default: float, *, required: bool = ..., positive: bool = ...,
               nonneg: bool = ..., unit: str = ..., max_abs: float | None = ...) -> float: ...

    @overload
    def number(self, key: str, default: None = ..., *, required: Literal[True],
               positive: bool = ..., nonneg: bool = ..., unit: str = ...,
               max_abs: float | None = ...) -> float: ...

    @overload
    def number(self, key: str, default: None = ..., *, required: bool = ..., positive: bool = ...,
               nonneg: bool = ..., unit: str = ..., max_abs: float | None = ...) -> float | None: ...

    def number(self, key: str, default: float | None = None, *, required: bool = False,
               positive: bool = False, nonneg: bool = False, unit: str = "",
               max_abs: float | None = None) -> float | None:
        """A finite number (``required``: or an error naming the key; else ``default``);
        ``max_abs`` bounds its magnitude."""
        value = self.raw(key, default, required)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(key, f"must be a number, not {value!r}",
                             f"write a plain number{' in ' + unit if unit else ''}")
        try:
            value = float(value)
        except OverflowError:  # a TOML integer of hundreds of digits
            raise self.error(key, f"{str(value)[:12]}... ({len(str(value))} digits) is too large "
                             "for a number", "write a number of a mission's size") from None
        if not math.isfinite(value):
            raise self.error(key, f"must be finite, not {value}", "write a finite number")
        if positive and value <= 0:
            raise self.error(key, f"must be > 0, not {value:g}", "use a positive value")
        if nonneg and value < 0:
            raise self.error(key, f"must be >= 0, not {value:g}", "use zero or a positive value")
        if max_abs is not None and abs(value) > max_abs:
            within = f"at most {max_abs:g}" if positive or nonneg else f"within +-{max_abs:g}"
            raise self.error(key, f"{value:g}{' ' + unit if unit else ''} is out of range: it must "
                             f"be {within}{' ' + unit if unit else ''}",
                             "check the number and its [units]")
        return value

    def integer(self, key: str, default: int, *, lo: int, hi: int) -> int:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.error(key, f"must be an integer, not {value!r}", "write a whole number")
        if not lo <= value <= hi:
            raise self.error(key, f"must be in {lo}..{hi}, not {value}", f"use {lo}..{hi}")
        return value

    def int_list(self, key: str, *, lo: int, hi: int) -> tuple[int, ...]:
        value = self.raw(key, [])
        if not isinstance(value, list):
            raise self.error(key, f"must be a list of integers, not {value!r}",
                             "write it as [a, b, c]")
        for item in value:
            if isinstance(item, bool) or not isinstance(item, int) or not lo <= item <= hi:
                raise self.error(key, f"has {item!r}; every item must be an integer in {lo}..{hi}",
                                 f"use integers in {lo}..{hi}")
        if len(set(value)) != len(value):
            raise self.error(key, f"has repeated ids {value}", "give each wheel its own id")
        return tuple(value)

    def choice(self, key: str, choices: tuple[str, ...] | Mapping[str, Any], default: str,
               *, required: bool = False) -> str:
        value = self.raw(key, default, required)
        if not isinstance(value, str) or value not in choices:
            raise self.error(key, f"unknown value {value!r}",
                             "use one of " + ", ".join(repr(c) for c in choices))
        return value

    def boolean(self, key: str, default: bool) -> bool:
        value = self.raw(key, default)
        if not isinstance(value, bool):
            raise self.error(key, f"must be true or false, not {value!r}", "write true or false")
        return value

    def sub(self, key: str) -> "TomlTable":
        self.used.add(key)
        return TomlTable(self.source, self._field(key), self.data.get(key, {}))

    def finish(self) -> None:
        unknown = sorted(set(self.data) - self.used)
        if unknown:
            key = unknown[0]
            known = ", ".join(sorted(self.used)) or "none"
            raise self.error(key, "unknown key", f"remove it or correct the spelling; known keys: {known}")
