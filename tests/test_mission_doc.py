"""streamer/MISSION.md documents exactly the keys the mission parser accepts.

The accepted keys are not listed here: they are read out of the parser itself.
Every table of a mission rejects a key it does not know and names, in its error,
every key it does know (the same set it used for the check), so the test puts an
unknown key into each table in turn and collects those sets.  Sub-tables are
found the same way (a key whose value can hold an unknown key of its own), and
the variants a table depends on (each ``[robot] kind``, each ``[stream]
protocol``) come from the parser's own "use one of" message for a bad value.
The documented keys are the key column of MISSION.md's tables under each
``[section]`` heading.  The example missions in MISSION.md must parse.
"""

from __future__ import annotations

import copy
import functools
import re
from pathlib import Path
from typing import Any

import pytest

from streamer.errors import MissionError
from streamer.mission import parse_mission

DOC = Path(__file__).resolve().parent.parent / "streamer" / "MISSION.md"
PROBE = "zz_not_a_key"

BASE: dict[str, Any] = {
    "units": {"length": "m", "angle": "deg"},
    "path": {"d1": 0.3, "d2": 0.3},
    "robot": {"kind": "omni3", "wheel_radius": 0.05, "base_radius": 0.2,
              "max_wheel_speed": 60.0, "max_wheel_accel": 400.0},
    "stream": {"rate_hz": 1000},
    "waypoints": [{"x": 0.0, "y": 0.0, "v": 0.0, "heading": 0.0},
                  {"x": 1.0, "y": 0.0, "v": 0.5, "heading": 0.0}],
}
# what a robot kind needs beyond BASE's omni robot (values only: the key sets come from the parser)
KIND_EXTRA: dict[str, dict[str, Any]] = {
    "omni": {"wheel_angles": [90, 210, 330]},
    "mecanum": {"half_length": 0.2, "half_width": 0.15},
}
KIND_DROP = {"mecanum": ("base_radius",)}


# --------------------------------------------------------------------------- a small TOML writer

def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, list) and not any(isinstance(i, dict) for i in v):
        return "[" + ", ".join(_value(i) for i in v) + "]"
    raise TypeError(v)


def _dump(doc: dict[str, Any], prefix: str = "") -> list[str]:
    lines = [f"{k} = {_value(v)}" for k, v in doc.items()
             if not isinstance(v, dict) and not (isinstance(v, list) and v and isinstance(v[0], dict))]
    for k, v in doc.items():
        name = f"{prefix}{k}"
        if isinstance(v, dict):
            lines += ["", f"[{name}]", *_dump(v, name + ".")]
        elif isinstance(v, list) and v and isinstance(v[0], dict):
            for item in v:
                lines += ["", f"[[{name}]]", *_dump(item, name + ".")]
    return lines


def _parse(doc: dict[str, Any]) -> None:
    parse_mission("\n".join(_dump(doc)).encode(), source="probe.toml")


# --------------------------------------------------------------------------- the parser's key sets

def _at(doc: dict[str, Any], path: tuple[str, ...]) -> dict[str, Any]:
    node: Any = doc
    for part in path:
        child = node.get(part)
        node = child[0] if isinstance(child, list) else node.setdefault(part, {})
    return node


def _known_keys(doc: dict[str, Any], path: tuple[str, ...]) -> set[str] | None:
    """The keys the table at ``path`` knows, or None when ``path`` is not a table."""
    probe = copy.deepcopy(doc)
    _at(probe, path)[PROBE] = 1
    field = re.sub(r"\[\d+\]", "", ".".join((*path, PROBE)))
    try:
        _parse(probe)
    except MissionError as err:
        if re.sub(r"\[\d+\]", "", err.field or "") == field and err.message == "unknown key":
            listed = re.search(r"known keys: (.*)$", err.fix or "")
            assert listed, f"the unknown-key error no longer lists the known keys: {err}"
            return set(listed.group(1).split(", "))
        if path and re.sub(r"\[\d+\]", "", err.field or "") == re.sub(r"\[\d+\]", "", ".".join(path)):
            return None  # the parser wants a value here, not a table
        raise AssertionError(f"probe of [{'.'.join(path)}] failed otherwise: {err}") from err
    return None  # a value that ignores what it holds is no table


def _collect(doc: dict[str, Any], path: tuple[str, ...], out: set[str]) -> None:
    keys = _known_keys(doc, path)
    assert keys is not None, f"[{'.'.join(path)}] did not report its keys"
    for key in keys - {"none"}:
        out.add(".".join((*path, key)))
        value = _at(doc, path).get(key)
        if isinstance(value, (dict, list)) and (isinstance(value, dict) or
                                                (value and isinstance(value[0], dict))):
            _collect(doc, (*path, key), out)
        elif value is None:
            trial = copy.deepcopy(doc)
            _at(trial, path)[key] = {}
            if _known_keys(trial, (*path, key)) is not None:
                _collect(trial, (*path, key), out)


def _choices(doc: dict[str, Any], path: tuple[str, ...], key: str) -> list[str]:
    """The values the parser offers for ``key`` ("use one of 'a', 'b'") on a bad value."""
    probe = copy.deepcopy(doc)
    _at(probe, path)[key] = PROBE
    with pytest.raises(MissionError) as info:
        _parse(probe)
    return re.findall(r"'([^']+)'", info.value.fix or "")


def _robot(kind: str) -> dict[str, Any]:
    robot = {k: v for k, v in BASE["robot"].items() if k not in KIND_DROP.get(kind, ())}
    return {**robot, "kind": kind, **KIND_EXTRA.get(kind, {})}


@functools.lru_cache(maxsize=None)
def accepted_keys() -> frozenset[str]:
    """Every dotted key any variant of a mission accepts, e.g. ``stream.odrive.node_ids``."""
    _parse(BASE)  # the base mission itself is valid
    kinds = _choices(BASE, ("robot",), "kind")
    protocols = _choices(BASE, ("stream",), "protocol")
    assert len(kinds) >= 2 and len(protocols) >= 2, (kinds, protocols)
    out: set[str] = set()
    for kind in kinds:
        for protocol in protocols:
            doc = copy.deepcopy(BASE)
            doc["robot"] = _robot(kind)
            doc["stream"]["protocol"] = protocol
            _collect(doc, (), out)
    return frozenset(out)


# --------------------------------------------------------------------------- the document's keys

HEADING = re.compile(r"^#{2,4} `?\[{1,2}([a-z_.]+)\]{1,2}`?")
ROW_KEY = re.compile(r"^\| `([a-z0-9_]+)` \|")


def documented_keys(text: str) -> set[str]:
    """``[section]`` headings and the key column of the tables under them."""
    out: set[str] = set()
    section: str | None = None
    for line in text.splitlines():
        if line.startswith("#"):
            match = HEADING.match(line)
            section = match.group(1) if match else None
            if section:
                out.add(section)
        elif section and (match := ROW_KEY.match(line)):
            out.add(f"{section}.{match.group(1)}")
    return out


def documented_rows(text: str) -> dict[str, str]:
    """Dotted key -> the table row that documents it."""
    out: dict[str, str] = {}
    section: str | None = None
    for line in text.splitlines():
        if line.startswith("#"):
            match = HEADING.match(line)
            section = match.group(1) if match else None
        elif section and (match := ROW_KEY.match(line)):
            out[f"{section}.{match.group(1)}"] = line
    return out


def test_every_choice_the_parser_offers_is_documented_with_its_key():
    # a key that takes one of a few words names them when given a wrong one; each must be in its row
    rows = documented_rows(DOC.read_text())
    checked = 0
    for key in sorted(accepted_keys()):
        path, _, name = key.rpartition(".")
        if not path or key not in rows:
            continue
        probe = copy.deepcopy(BASE)
        _at(probe, tuple(path.split(".")))[name] = PROBE
        try:
            _parse(probe)
        except MissionError as err:
            if not (err.fix or "").startswith("use one of"):
                continue
            words = re.findall(r"'([^']+)'", err.fix or "")
            missing = [w for w in words if f'`"{w}"`' not in rows[key]]
            assert not missing, f"MISSION.md row of {key} does not name {missing}"
            checked += 1
    assert checked >= 10  # [units], posture, kind, protocol and the [stream.<name>] states


def test_the_probe_finds_what_a_hand_check_knows():
    # a few keys named in the issue, to show the probe reaches conditional and nested tables
    keys = accepted_keys()
    for key in ("robot.gear_ratio", "robot.directions", "robot.wheel_offset", "robot.wheel_angles",
                "robot.half_length", "robot.half_width", "stream.scale", "stream.base_id",
                "waypoints.d1", "waypoints.d2", "stream.odrive.node_ids", "stream.vesc.pole_pairs",
                "stream.canopen.sync_id", "units.length"):
        assert key in keys, key
    assert not any(PROBE in k for k in keys)


def test_every_accepted_key_is_documented():
    missing = sorted(accepted_keys() - documented_keys(DOC.read_text()))
    assert not missing, f"streamer/MISSION.md does not document: {', '.join(missing)}"


def test_every_documented_key_is_accepted():
    extra = sorted(documented_keys(DOC.read_text()) - accepted_keys())
    assert not extra, f"streamer/MISSION.md documents keys the parser rejects: {', '.join(extra)}"


def test_the_document_detects_a_missing_key():
    text = DOC.read_text()
    assert "| `gear_ratio` |" in text
    assert "robot.gear_ratio" not in documented_keys(text.replace("| `gear_ratio` |", "| gear |"))


def test_the_example_missions_in_the_document_parse():
    blocks = re.findall(r"```toml\n(.*?)```", DOC.read_text(), flags=re.S)
    missions = [b for b in blocks if "[[waypoints]]" in b]
    assert missions, "MISSION.md has no example mission"
    for block in missions:
        mission = parse_mission(block.encode(), source="MISSION.md example")
        assert len(mission.waypoints) >= 2
