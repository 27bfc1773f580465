"""The ``TABLE.npz`` container: arrays plus a ``meta`` JSON string.

This module only moves arrays and JSON in and out of the file, checking what
a file can get wrong on its own (not a zip, pickled objects, a missing array,
a wrong dtype or rank, meta that is not JSON).  The meaning of the contents
(CRC, the table's own invariants) is checked by :mod:`streamer.table`; the
meta's format, version, types and the arrays' shapes against it are checked here.
Config dataclasses (``RobotConfig``, ``StreamConfig``) go to and from JSON here.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
import zipfile
import zlib
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from .errors import TableError
from .fileio import atomic_output, check_input
from .mission import RobotConfig, StreamConfig
from .protocolconf import PROTOCOLS

FIX_REGENERATE = "regenerate it with `omnistream plan MISSION.toml -o TABLE.npz`"
# the version 1 layout before the protocol registry: a config field per protocol in "stream"
LEGACY_PROTOCOL_FIELDS = ("odrive", "vesc", "canopen")


def write_npz(path: str | Path, arrays: Mapping[str, np.ndarray], meta: Mapping[str, Any]) -> None:
    """Write ``arrays`` and ``meta`` (as a JSON string array) to ``path`` atomically."""
    payload: dict[str, Any] = dict(arrays)
    payload["meta"] = np.array(json.dumps(meta, sort_keys=True, allow_nan=False))
    with atomic_output(path, "wb") as fh:
        np.savez_compressed(fh, **payload)


def read_npz(path: str | Path, expected: Mapping[str, tuple[str, int]]) -> tuple[dict[str, np.ndarray], dict]:
    """Read the arrays named in ``expected`` (name -> (dtype kind, ndim)) and the meta dict.

    Kind ``"f"`` means float64 exactly, ``"i"`` any signed integer.

    Never unpickles.  Raises :class:`TableError` naming the file and the array.
    """
    source = str(path)
    check_input(path, "table", TableError)
    try:
        _check_zip_magic(path, source)
        loaded = np.load(path, allow_pickle=False)
        if not isinstance(loaded, np.lib.npyio.NpzFile):  # a bare .npy array
            raise TableError("is a single numpy array, not an .npz table", source=source,
                             fix=FIX_REGENERATE)
        with loaded as npz:
            names = set(npz.files)
            missing = [name for name in (*expected, "meta") if name not in names]
            if missing:
                raise TableError(f"has no array {missing[0]!r}", source=source, field=missing[0],
                                 fix=FIX_REGENERATE)
            arrays = {name: _checked(npz, name, kind, ndim, source)
                      for name, (kind, ndim) in expected.items()}
            meta = _meta(npz, source)
    except TableError:
        raise
    except FileNotFoundError as err:
        raise TableError("does not exist", source=source, fix="check the path") from err
    except OSError as err:
        raise TableError(f"cannot be read: {err.strerror or err}", source=source,
                         fix="check the path and permissions") from err
    except (zipfile.BadZipFile, zlib.error, EOFError, ValueError) as err:  # zlib: a corrupt member
        raise TableError(f"is not a readable omnistream table ({err})", source=source,
                         fix=FIX_REGENERATE) from err
    return arrays, meta


def _check_zip_magic(path: str | Path, source: str) -> None:
    """An .npz is a zip archive; anything else (a mission, a CSV) gets a message that says so."""
    with open(path, "rb") as fh:
        head = fh.read(4)
    if head not in (b"PK\x03\x04", b"\x93NUM"):  # zip (.npz), or a bare .npy said below
        what = "a mission file" if str(path).lower().endswith(".toml") else "not an .npz archive"
        raise TableError(f"is {what}, not a setpoint table", source=source, fix=FIX_REGENERATE)


def _checked(npz: Any, name: str, kind: str, ndim: int, source: str) -> np.ndarray:
    try:
        array = npz[name]
    except ValueError as err:  # object arrays need pickle, which we refuse
        raise TableError(f"array {name!r} cannot be loaded without pickle", source=source,
                         field=name, fix=FIX_REGENERATE) from err
    wrong_size = kind == "f" and array.dtype.itemsize != 8
    if array.dtype.kind != kind or wrong_size or array.ndim != ndim:
        raise TableError(f"array {name!r} is {array.dtype} with {array.ndim} dimension(s), expected "
                         f"{'float64' if kind == 'f' else 'integer'} with {ndim}", source=source,
                         field=name, fix=FIX_REGENERATE)
    return array


def _meta(npz: Any, source: str) -> dict:
    raw = _checked(npz, "meta", "U", 0, source)
    try:
        meta = json.loads(str(raw))
    except json.JSONDecodeError as err:
        raise TableError(f"meta is not JSON ({err.msg} at {err.pos})", source=source, field="meta",
                         fix=FIX_REGENERATE) from err
    except RecursionError:
        raise TableError("meta nests JSON arrays or objects too deep to read", source=source,
                         field="meta", fix=FIX_REGENERATE) from None
    if not isinstance(meta, dict):
        raise TableError("meta is not a JSON object", source=source, field="meta",
                         fix=FIX_REGENERATE)
    return meta

# --------------------------------------------------------------------------- meta checks

TABLE_FORMAT = "omnistream-setpoint-table"
TABLE_FORMAT_VERSION = 1


def hex_or_repr(value: Any) -> str:
    """An int as 0x%08x, anything else as repr (for messages)."""
    return f"0x{value:08x}" if isinstance(value, int) and not isinstance(value, bool) else repr(value)


def _meta_error(source: str, key: str, message: str) -> TableError:
    return TableError(message, source=source, field=f"meta.{key}", fix=FIX_REGENERATE)


def meta_number(meta: dict, key: str, source: str) -> float:
    """``meta[key]`` as a float; raises TableError unless it is a number."""
    value = meta.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _meta_error(source, key, f"must be a number, not {value!r}")
    return float(value)


def meta_string(meta: dict, key: str, source: str) -> str:
    """``meta[key]``; raises TableError unless it is a string."""
    value = meta.get(key)
    if not isinstance(value, str):
        raise _meta_error(source, key, f"must be a string, not {value!r}")
    return value


def meta_list(meta: dict, key: str, source: str) -> list:
    """``meta[key]``; raises TableError unless it is a list."""
    value = meta.get(key)
    if not isinstance(value, list):
        raise _meta_error(source, key, f"must be a list, not {value!r}")
    return value


def check_format(meta: dict, source: str) -> None:
    """The meta must say this format and this version."""
    if meta.get("format") != TABLE_FORMAT:
        raise _meta_error(source, "format", f"is {meta.get('format')!r}, not {TABLE_FORMAT!r}")
    version = meta.get("format_version")
    if version != TABLE_FORMAT_VERSION or isinstance(version, bool):
        raise _meta_error(source, "format_version",
                          f"is {version!r}; this omnistream reads version {TABLE_FORMAT_VERSION}")


def check_shapes(arrays: dict, meta: dict, robot: RobotConfig, source: str) -> None:
    """Every array has the meta's rows; ``wheel`` has the robot's wheels."""
    rows, wheels = meta.get("rows"), meta.get("n_wheels")
    for name, array in arrays.items():
        if array.shape[0] != rows:
            raise TableError(f"array {name!r} has {array.shape[0]} rows, meta says {rows!r}",
                             source=source, field=name, fix=FIX_REGENERATE)
    if arrays["wheel"].shape[1] != wheels or wheels != robot.n_wheels:
        raise TableError(f"array 'wheel' has {arrays['wheel'].shape[1]} columns, meta says "
                         f"{wheels!r} and the {robot.kind} robot has {robot.n_wheels}",
                         source=source, field="wheel", fix=FIX_REGENERATE)


def check_time(t_s: np.ndarray, rate_hz: float, source: str) -> None:
    """Array ``t`` must be k / rate_hz."""
    expected = np.arange(len(t_s)) / rate_hz
    if not np.allclose(t_s, expected, rtol=0.0, atol=1e-9):
        raise TableError(f"array 't' is not k / rate_hz for rate_hz = {rate_hz:g}",
                         source=source, field="t", fix=FIX_REGENERATE)


# --------------------------------------------------------------------------- config <-> JSON


# A config field whose ``metadata`` has this key set is left out of a table while it holds its
# default, and a table without it reads as the default: a key added later (an optional limit)
# changes neither the tables of missions that do not use it nor the reading of older tables.
OMIT_DEFAULT = "table_omit_default"


def config_to_json(config: Any) -> dict:
    """A frozen config dataclass as a JSON-able dict (tuples become lists)."""
    data = json.loads(json.dumps(dataclasses.asdict(config)))
    for f in dataclasses.fields(config):
        if f.metadata.get(OMIT_DEFAULT) and getattr(config, f.name) == f.default:
            data.pop(f.name, None)
    return data


def config_from_json(cls: type, data: Any, *, source: str, field: str,
                     exclude: tuple[str, ...] = ()) -> Any:
    """Rebuild config dataclass ``cls`` from :func:`config_to_json` output.

    Every field must be present with the right JSON type (``exclude``: fields left at their
    default, read by the caller); raises :class:`TableError`.
    """
    if not isinstance(data, dict):
        raise _bad(source, field, "is not a JSON object")
    hints = typing.get_type_hints(cls)
    fields = {f.name for f in dataclasses.fields(cls)} - set(exclude)
    unknown = sorted(set(data) - fields)
    if unknown:
        raise _bad(source, f"{field}.{unknown[0]}", "is not a field of this table version")
    values = {}
    optional = {f.name: f.default for f in dataclasses.fields(cls) if f.metadata.get(OMIT_DEFAULT)}
    for name in sorted(fields):
        if name not in data and name in optional:
            values[name] = optional[name]
            continue
        if name not in data:
            raise _bad(source, f"{field}.{name}", "is missing")
        values[name] = _value(hints[name], data[name], source, f"{field}.{name}")
    return cls(**values)


def stream_from_json(data: Any, *, source: str, field: str = "stream") -> StreamConfig:
    """A table's ``StreamConfig``: its fields, and ``config`` as the config class of its
    protocol's registry entry (``null`` for a protocol without a ``[stream.<name>]`` table).
    A table written before the registry (a config field per protocol) is read too: the
    protocol's own is kept.  Raises :class:`TableError`."""
    if not isinstance(data, dict):
        raise _bad(source, field, "is not a JSON object")
    data = dict(data)
    legacy = {k: data.pop(k) for k in LEGACY_PROTOCOL_FIELDS if k in data and "config" not in data}
    raw = data.pop("config") if "config" in data else legacy.get(data.get("protocol"))
    stream = config_from_json(StreamConfig, data, source=source, field=field, exclude=("config",))
    entry = PROTOCOLS.get(stream.protocol)  # an unknown protocol: streamer.tableconfig says so
    cls = entry.config_class() if entry is not None else None
    if cls is None:
        if raw is not None and not legacy:
            raise _bad(source, f"{field}.config", f"must be null: protocol {stream.protocol!r} has "
                       "no [stream.<name>] table")
        return stream
    config = config_from_json(cls, raw, source=source, field=f"{field}.config")
    return dataclasses.replace(stream, config=config)


def _value(hint: Any, value: Any, source: str, field: str) -> Any:
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return config_from_json(hint, value, source=source, field=field)
    options = typing.get_args(hint) if isinstance(hint, types.UnionType) else (hint,)
    for option in options:
        converted = _as(option, value)
        if converted is not _NO:
            return converted
    raise _bad(source, field, f"has {value!r}, not a {hint}")


_NO = object()


def _as(option: Any, value: Any) -> Any:
    origin = typing.get_origin(option)
    if option is type(None):
        return None if value is None else _NO
    if origin is tuple:
        item = typing.get_args(option)[0]
        if not isinstance(value, list):
            return _NO
        items = [_as(item, v) for v in value]
        return _NO if any(i is _NO for i in items) else tuple(items)
    if isinstance(value, bool):
        return value if option is bool else _NO
    if option is float and isinstance(value, (int, float)):
        return float(value)
    if option in (int, str) and isinstance(value, option):
        return value
    return _NO


def _bad(source: str, field: str, message: str) -> TableError:
    return TableError(message, source=source, field=f"meta.{field}", fix=FIX_REGENERATE)
