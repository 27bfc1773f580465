"""The example missions (streamer/examples) as ``speed = "fastest"`` missions, for the tests and
the planner benchmark: the same waypoints (so the same paths), a posture law in s, and, for the
comparison with TOPP-RA, constant posture and no interior speed bounds."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from streamer.mission import Mission, parse_mission

EXAMPLES = Path(__file__).resolve().parent.parent / "streamer" / "examples"
NAMES = ("fig2", "table2", "table3")


def _value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return '"' + v + '"'
    if isinstance(v, list):
        return "[" + ", ".join(_value(i) for i in v) + "]"
    return repr(v)


def to_toml(doc: dict[str, Any]) -> str:
    """A mission dict as TOML (tables of scalars, and [[waypoints]])."""
    out = []
    for name, table in doc.items():
        if name == "waypoints":
            continue
        out.append(f"[{name}]")
        out += [f"{k} = {_value(v)}" for k, v in table.items()]
    for wp in doc["waypoints"]:
        out.append("[[waypoints]]")
        out += [f"{k} = {_value(v)}" for k, v in wp.items()]
    return "\n".join(out) + "\n"


def fastest_doc(name: str, *, constant_posture: bool = False, interior_v: bool = True,
                posture: str = "cycloidal") -> dict[str, Any]:
    """Example ``name`` with ``speed = "fastest"``; ``constant_posture`` drops theta and omega,
    ``interior_v = False`` drops the interior waypoints' v (no bound there)."""
    doc = tomllib.loads((EXAMPLES / f"{name}.toml").read_text())
    doc.setdefault("path", {}).update(speed="fastest", posture=posture)
    last = len(doc["waypoints"]) - 1
    for i, wp in enumerate(doc["waypoints"]):
        if constant_posture:
            wp.pop("theta", None)
            wp.pop("omega", None)
        if not interior_v and 0 < i < last:
            wp.pop("v")
    return doc


def fastest_mission(name: str, **options: Any) -> Mission:
    text = to_toml(fastest_doc(name, **options))
    return parse_mission(text.encode(), source=f"{name}-fastest.toml")
