"""The bad inputs a new user gives, as data: every command, every mission key with a wrong type
or an absurd value, broken tables, wrong options.  ``tests/test_bad_inputs.py`` runs them.

A :class:`Case` is a command line (``{d}`` is the case's own empty directory), the files to make
there first, and what the contract says must happen: exit 2 for bad input (exit 1 for a bus or
port failure) with exactly one line on stderr that contains each of ``needles`` and a fix, no
traceback, and the directory exactly as it was (no output, no temporary, inputs untouched).
"""

from __future__ import annotations

import io
import os
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Union

import numpy as np

REPO = Path(__file__).resolve().parent.parent

# A file to make: bytes, DIR (a directory), or a function of (path, good table bytes).
DIR = object()
Maker = Union[bytes, object, Callable[[Path, bytes], None]]


@dataclass(frozen=True)
class Case:
    id: str
    argv: tuple[str, ...]
    files: dict[str, Maker] = field(default_factory=dict)
    code: int = 2
    needles: tuple[str, ...] = ()
    prog: str = "streamer"          # python -m PROG
    subprocess: bool = False        # run as a process (stream, signals); else in-process main()
    env: dict[str, str] = field(default_factory=dict)


# --------------------------------------------------------------------------- missions as data

def base_sections() -> dict:
    """A small valid mission (3 waypoints, 2 m, 200 Hz): TOML literal values by section."""
    return {
        "units": {"length": '"m"', "angle": '"deg"'},
        "path": {"d1": "0.3", "d2": "0.3", "posture": '"cycloidal"'},
        "robot": {"kind": '"omni3"', "wheel_radius": "0.05", "base_radius": "0.2",
                  "max_wheel_speed": "60.0", "max_wheel_accel": "400.0"},
        "stream": {"rate_hz": "200", "protocol": '"native"'},
        "waypoints": [
            {"x": "0", "y": "0", "v": "0", "heading": "0", "theta": "0", "omega": "0"},
            {"x": "0.5", "y": "0", "v": "0.3", "heading": "0", "theta": "10", "omega": "0"},
            {"x": "1.0", "y": "0.2", "v": "0", "heading": "20", "theta": "20", "omega": "0"},
        ],
    }


def toml_of(sections: dict) -> str:
    out = []
    for name, body in sections.items():
        if name == "waypoints":
            for wp in body:
                out.append("[[waypoints]]")
                out += [f"{k} = {v}" for k, v in wp.items()]
                out.append("")
            continue
        out.append(f"[{name}]")
        out += [f"{k} = {v}" for k, v in body.items()]
        out.append("")
    return "\n".join(out)


def mission(edit: Callable[[dict], None] | None = None) -> bytes:
    sections = base_sections()
    if edit is not None:
        edit(sections)
    return toml_of(sections).encode()


def setting(section: str, key: str, value: str | None) -> Callable[[dict], None]:
    """An edit: ``[section] key = value`` (None: remove it); ``waypoints[i]`` as a section."""
    def edit(s: dict) -> None:
        if section.startswith("waypoints["):
            table = s["waypoints"][int(section[10:-1])]
        else:
            table = s.setdefault(section, {})
        if value is None:
            table.pop(key, None)
        else:
            table[key] = value
    return edit


def edits(*fns: Callable[[dict], None]) -> Callable[[dict], None]:
    def edit(s: dict) -> None:
        for fn in fns:
            fn(s)
    return edit


def plan_case(case_id: str, edit: Callable[[dict], None], *needles: str,
              command: str = "plan") -> Case:
    """``plan m.toml -o t.npz`` (or plot/stream) of the base mission with ``edit``."""
    argv = {"plan": ("plan", "{d}/m.toml", "-o", "{d}/t.npz"),
            "plot": ("plot", "{d}/m.toml", "-o", "{d}/f.png"),
            "stream": ("stream", "{d}/m.toml", "--dry-run", "--quiet")}[command]
    return Case(f"{command}-{case_id}", argv, {"m.toml": mission(edit)},
                needles=("{d}/m.toml", *needles))


# Every key of the mission, the wrong types and values to try on it.  A value that is valid for
# the key (e.g. x = -1) is not listed.
NUMBER_KEYS = {
    # (section, key): extra bad literals beyond the wrong types
    ("path", "d1"): ["0", "-0.3", "nan", "inf", "1e308"],
    ("path", "d2"): ["0", "-1", "nan", "-inf"],
    ("robot", "wheel_radius"): ["0", "-0.05", "nan", "inf", "1e308", "1e-300"],
    ("robot", "base_radius"): ["0", "-0.2", "nan", "1e308", "1e-300"],
    ("robot", "max_wheel_speed"): ["0", "-60", "nan", "inf", "1e-300"],
    ("robot", "max_wheel_accel"): ["0", "-400", "nan", "inf", "1e-300"],
    ("robot", "wheel_offset"): ["nan", "inf", "1e308"],
    ("robot", "gear_ratio"): ["0", "-1", "nan", "inf", "1e308", "1e-300"],
    ("stream", "rate_hz"): ["0", "-200", "nan", "inf", "0.5", "1e9"],
    ("stream", "scale"): ["0", "-0.01", "nan", "inf", "1e-300", "1e308", "1e-9"],
    ("stream", "base_id"): ["-1", "2041", "0x800", "99999999999999999999", "256.0", '"0x100"'],
    ("waypoints[1]", "x"): ["nan", "inf", "1e300"],
    ("waypoints[1]", "y"): ["nan", "-inf", "1e300"],
    ("waypoints[1]", "v"): ["-0.3", "nan", "inf", "1e308", "1e-300"],
    ("waypoints[1]", "heading"): ["nan", "inf", "1e300"],
    ("waypoints[1]", "theta"): ["nan", "inf", "1e300"],
    ("waypoints[1]", "omega"): ["nan", "inf", "1e300"],
    ("waypoints[1]", "d1"): ["0", "-1", "nan", "1e308"],
    ("waypoints[1]", "d2"): ["0", "-1", "inf"],
}
WRONG_TYPES = {"string": '"1"', "list": "[1, 2]", "table": "{ a = 1 }", "bool": "true",
               "date": "1979-05-27"}
CHOICE_KEYS = {
    ("units", "length"): ['"inch"', '"M"', '""', '"metre"', "1", "[\"m\"]"],
    ("units", "angle"): ['"grad"', '"Deg"', "true", "{ a = 1 }"],
    ("path", "posture"): ['"spline"', '"Paper"', "1"],
    ("path", "scale_time"): ["1", "0", '"true"', '"yes"', "[true]"],
    ("robot", "kind"): ['"tank"', '"omni5"', '"Omni3"', '"diff"', "3", "[\"omni3\"]", '""'],
    ("stream", "protocol"): ['"ethercat"', '"Native"', '"can"', "1", "[\"native\"]"],
}


def mission_cases() -> list[Case]:
    cases: list[Case] = []
    for (section, key), bad in NUMBER_KEYS.items():
        field_name = f"{section}.{key}"
        for kind, literal in WRONG_TYPES.items():
            cases.append(plan_case(f"{field_name}-{kind}", setting(section, key, literal),
                                   field_name))
        for literal in bad:
            cases.append(plan_case(f"{field_name}={literal}", setting(section, key, literal),
                                   field_name))
    for (section, key), bad in CHOICE_KEYS.items():
        field_name = f"{section}.{key}"
        for literal in bad + ([WRONG_TYPES["table"]] if "{" not in "".join(bad) else []):
            cases.append(plan_case(f"{field_name}={literal}", setting(section, key, literal),
                                   field_name))
    # whole tables of the wrong type
    for name in ("units", "path", "robot", "stream"):
        for literal in ('"x"', "1", "[1, 2]"):
            def edit(s: dict, name=name, literal=literal) -> None:
                del s[name]
                s.setdefault("_top", {})
            text_edit = edit
            cases.append(Case(f"plan-{name}-is-{literal}", ("plan", "{d}/m.toml", "-o", "{d}/t.npz"),
                              {"m.toml": f"{name} = {literal}\n".encode()
                               + mission(text_edit).replace(b"[_top]\n", b"")},
                              needles=("{d}/m.toml", name)))
    cases.append(Case("plan-waypoints-is-table", ("plan", "{d}/m.toml", "-o", "{d}/t.npz"),
                      {"m.toml": mission(lambda s: s.pop("waypoints")) + b"\n[waypoints]\nx = 1\n"},
                      needles=("{d}/m.toml", "waypoints")))
    cases.append(Case("plan-waypoints-is-list-of-numbers", ("plan", "{d}/m.toml", "-o", "{d}/t.npz"),
                      {"m.toml": b"waypoints = [1, 2, 3]\n" + mission(lambda s: s.pop("waypoints"))},
                      needles=("{d}/m.toml", "waypoints")))
    cases.append(Case("plan-waypoints-is-string", ("plan", "{d}/m.toml", "-o", "{d}/t.npz"),
                      {"m.toml": b'waypoints = "a"\n' + mission(lambda s: s.pop("waypoints"))},
                      needles=("{d}/m.toml", "waypoints")))
    cases.append(Case("plan-waypoints-item-not-table", ("plan", "{d}/m.toml", "-o", "{d}/t.npz"),
                      {"m.toml": b"waypoints = [{x = 0, y = 0, v = 0, heading = 0}, 5]\n"
                       + mission(lambda s: s.pop("waypoints"))},
                      needles=("{d}/m.toml", "waypoints[1]")))

    def wps(*points: tuple[str, str, str]) -> Callable[[dict], None]:
        def edit(s: dict) -> None:
            s["waypoints"] = [{"x": x, "y": y, "v": v, "heading": "0"} for x, y, v in points]
        return edit

    waypoint_sets = {
        "empty-list": (lambda s: s.update(waypoints=[]), "waypoints"),
        "one-waypoint": (wps(("0", "0", "1")), "waypoints"),
        "duplicate-consecutive": (wps(("0", "0", "0"), ("1", "0", "1"), ("1", "0", "1"),
                                      ("2", "0", "0")), "waypoints[2]"),
        "all-identical": (wps(("1", "1", "1"), ("1", "1", "1"), ("1", "1", "1")), "waypoints[1]"),
        "all-at-rest": (wps(("0", "0", "0"), ("1", "0", "0")), "waypoints[1].v"),
        "nearly-identical": (wps(("0", "0", "0"), ("1e-12", "0", "1")), "waypoints[1]"),
        "missing-x": (lambda s: s["waypoints"][1].pop("x"), "waypoints[1].x"),
        "missing-heading": (lambda s: s["waypoints"][0].pop("heading"), "waypoints[0].heading"),
        "unknown-key": (setting("waypoints[1]", "speed", "1"), "waypoints[1].speed"),
        "d1-on-last": (setting("waypoints[2]", "d1", "0.5"), "waypoints[2].d1"),
        "d2-on-last": (setting("waypoints[2]", "d2", "0.5"), "waypoints[2].d2"),
        "theta-only-strings": (setting("waypoints[0]", "theta", '"30deg"'), "waypoints[0].theta"),
        "heading-with-unit": (setting("waypoints[0]", "heading", '"0 deg"'), "waypoints[0].heading"),
        "x-as-expression": (setting("waypoints[1]", "x", '"0.5*2"'), "waypoints[1].x"),
    }
    for name, (edit, field_name) in waypoint_sets.items():
        cases.append(plan_case(f"waypoints-{name}", edit, field_name))

    mecanum = edits(setting("robot", "kind", '"mecanum"'), setting("robot", "base_radius", None))
    robot = {
        "omni-no-angles": (setting("robot", "kind", '"omni"'), "robot.wheel_angles"),
        "omni-angles-two": (edits(setting("robot", "kind", '"omni"'),
                                  setting("robot", "wheel_angles", "[0, 180]")), "robot.wheel_angles"),
        "omni-angles-empty": (edits(setting("robot", "kind", '"omni"'),
                                    setting("robot", "wheel_angles", "[]")), "robot.wheel_angles"),
        "omni-angles-duplicate": (edits(setting("robot", "kind", '"omni"'),
                                        setting("robot", "wheel_angles", "[90, 90, 90]")),
                                  "robot.wheel_angles"),
        "omni-angles-collinear": (edits(setting("robot", "kind", '"omni"'),
                                        setting("robot", "wheel_angles", "[0, 180, 360]")),
                                  "robot.wheel_angles"),
        "omni-angles-strings": (edits(setting("robot", "kind", '"omni"'),
                                      setting("robot", "wheel_angles", '["a", "b", "c"]')),
                                "robot.wheel_angles"),
        "omni-angles-nan": (edits(setting("robot", "kind", '"omni"'),
                                  setting("robot", "wheel_angles", "[0, nan, 240]")),
                            "robot.wheel_angles"),
        "omni-angles-huge": (edits(setting("robot", "kind", '"omni"'),
                                   setting("robot", "wheel_angles", "[0, 1e300, 240]")),
                             "robot.wheel_angles"),
        "omni-angles-nine": (edits(setting("robot", "kind", '"omni"'),
                                   setting("robot", "wheel_angles",
                                           "[0, 40, 80, 120, 160, 200, 240, 280, 320]")),
                             "wheel"),
        "omni-angles-table": (edits(setting("robot", "kind", '"omni"'),
                                    setting("robot", "wheel_angles", "{ a = 1 }")),
                              "robot.wheel_angles"),
        "omni-angles-number": (edits(setting("robot", "kind", '"omni"'),
                                     setting("robot", "wheel_angles", "90")),
                               "robot.wheel_angles"),
        "omni-angles-bools": (edits(setting("robot", "kind", '"omni"'),
                                    setting("robot", "wheel_angles", "[true, false, true]")),
                              "robot.wheel_angles"),
        "omni3-with-angles": (setting("robot", "wheel_angles", "[0, 120, 240]"),
                              "robot.wheel_angles"),
        "mecanum-no-half": (mecanum, "robot.half_length"),
        "mecanum-base-radius": (edits(setting("robot", "kind", '"mecanum"'),
                                      setting("robot", "half_length", "0.2"),
                                      setting("robot", "half_width", "0.15")), "robot.base_radius"),
        "mecanum-zero-half": (edits(mecanum,
                                    setting("robot", "half_length", "0"),
                                    setting("robot", "half_width", "0")), "robot.half_length"),
        "mecanum-negative-half": (edits(mecanum,
                                        setting("robot", "half_length", "-0.2"),
                                        setting("robot", "half_width", "0.15")), "robot.half_length"),
        "mecanum-string-half": (edits(mecanum,
                                      setting("robot", "half_length", '"0.2"'),
                                      setting("robot", "half_width", "0.15")), "robot.half_length"),
        "mecanum-half-nan": (edits(mecanum,
                                   setting("robot", "half_length", "0.2"),
                                   setting("robot", "half_width", "nan")), "robot.half_width"),
        "mecanum-half-huge": (edits(mecanum,
                                    setting("robot", "half_length", "1e308"),
                                    setting("robot", "half_width", "1e308")), "robot.half_"),
        "mecanum-wheel-offset": (edits(mecanum,
                                       setting("robot", "half_length", "0.2"),
                                       setting("robot", "half_width", "0.15"),
                                       setting("robot", "wheel_offset", "45")), "robot.wheel_offset"),
        "omni3-half-length": (setting("robot", "half_length", "0.2"), "robot.half_length"),
        "directions-zero": (setting("robot", "directions", "[1, 0, 1]"), "robot.directions"),
        "directions-two": (setting("robot", "directions", "[1, 2, 1]"), "robot.directions"),
        "directions-short": (setting("robot", "directions", "[1, 1]"), "robot.directions"),
        "directions-long": (setting("robot", "directions", "[1, 1, 1, 1]"), "robot.directions"),
        "directions-bools": (setting("robot", "directions", "[true, true, true]"), "robot.directions"),
        "directions-half": (setting("robot", "directions", "[1.5, -1.0, 1.0]"), "robot.directions"),
        "directions-scalar": (setting("robot", "directions", "1"), "robot.directions"),
        "directions-table": (setting("robot", "directions", "{ a = 1 }"), "robot.directions"),
        "missing-kind": (setting("robot", "kind", None), "robot.kind"),
        "missing-max-speed": (setting("robot", "max_wheel_speed", None), "robot.max_wheel_speed"),
        "missing-base-radius": (setting("robot", "base_radius", None), "robot.base_radius"),
        "int16-overflow-scale": (setting("stream", "scale", "1e-6"), "stream.scale"),
        "int16-overflow-gear": (setting("robot", "gear_ratio", "1e5"), "gear_ratio"),
        "limits-tiny": (setting("robot", "max_wheel_speed", "1e-3"), "max_wheel_speed"),
        # plans within every wheel limit, then misses its path by metres: condition number 1.6e5
        "omni-angles-near-singular": (edits(setting("robot", "kind", '"omni"'),
                                            setting("robot", "wheel_angles", "[0, 180, 0.001]")),
                                      "robot.wheel_angles"),
        "omni-angles-one-side": (edits(setting("robot", "kind", '"omni"'),
                                       setting("robot", "wheel_angles", "[0, 30, 60]")),
                                 "robot.wheel_angles"),
    }
    for name, (edit, field_name) in robot.items():
        cases.append(plan_case(f"robot-{name}", edit, field_name))

    protocols = {
        "odrive-table-for-native": ("[stream.odrive]\nnode_ids = [1, 2]\n", "stream.odrive.node_ids"),
        "vesc-unknown-key": ("[stream.vesc]\nfoo = 1\n", "stream.vesc.foo"),
        "unknown-protocol-table": ("[stream.ethercat]\nx = 1\n", "stream.ethercat"),
        "odrive-ids-string": ('[stream.odrive]\nnode_ids = "1,2,3"\n', "stream.odrive.node_ids"),
        "odrive-ids-negative": ("[stream.odrive]\nnode_ids = [-1, 2, 3]\n", "stream.odrive.node_ids"),
        "odrive-ids-huge": ("[stream.odrive]\nnode_ids = [1, 2, 999]\n", "stream.odrive.node_ids"),
        "odrive-ids-floats": ("[stream.odrive]\nnode_ids = [1.0, 2.0, 3.0]\n", "stream.odrive.node_ids"),
        "odrive-ids-bools": ("[stream.odrive]\nnode_ids = [true, false, true]\n", "stream.odrive.node_ids"),
        "odrive-ids-table": ("[stream.odrive.node_ids]\na = 1\n", "stream.odrive.node_ids"),
        "odrive-is-number": ("", "stream.odrive"),
        "canopen-ids-zero": ("[stream.canopen]\nnode_ids = [0, 2, 3]\n", "stream.canopen.node_ids"),
        "vesc-ids-repeated": ("[stream.vesc]\ncontroller_ids = [1, 1, 2]\n", "stream.vesc.controller_ids"),
    }
    for name, (extra, field_name) in protocols.items():
        if name == "odrive-is-number":
            text = mission(setting("stream", "odrive", "5"))
        else:
            text = mission() + b"\n" + extra.encode()
        cases.append(Case(f"plan-stream-{name}", ("plan", "{d}/m.toml", "-o", "{d}/t.npz"),
                          {"m.toml": text}, needles=("{d}/m.toml", field_name)))
    proto_keys = {
        "odrive": {"start_state": ['"open"', "1"], "end_state": ['"off"'],
                   "set_controller_mode": ["1", '"yes"'], "state_delay_s": ["-1", "1e308", "nan"],
                   "bitrate": ["5000000", "0", '"1M"', "500000.0"],
                   "heartbeat_rate_hz": ["-1", "1e308", '"10"'], "encoder_rate_hz": ["1e308"],
                   "listen": ["1"]},
        "vesc": {"end_state": ['"coast"'], "brake_current_a": ["-1", "1e308", "nan"],
                 "pole_pairs": ["0", "7.5", "1000"], "bitrate": ["5000000"],
                 "status_rate_hz": ["1e308", "-5"], "listen": ['"true"']},
        "canopen": {"velocity_unit": ['"rad/s"'], "counts_per_rev": ["0", "1e9", "4096.5"],
                    "rpdo_cob_id_base": ["0", "0x800"], "sync_id": ["0", "0x800"],
                    "operation_mode": ['"cst"'], "end_state": ['"off"'],
                    "heartbeat_node_id": ["128", "-1"], "heartbeat_period_s": ["0", "1e308", "nan"],
                    "state_delay_s": ["1e308"], "bitrate": ["2000000"]},
    }
    for proto, keys in proto_keys.items():
        for key, literals in keys.items():
            for literal in literals + ["[1, 2]"]:
                text = mission(setting("stream", "protocol", f'"{proto}"')) + \
                    f"\n[stream.{proto}]\n{key} = {literal}\n".encode()
                cases.append(Case(f"plan-stream.{proto}.{key}={literal}",
                                  ("plan", "{d}/m.toml", "-o", "{d}/t.npz"), {"m.toml": text},
                                  needles=("{d}/m.toml", f"stream.{proto}.{key}")))
    for proto, key in (("odrive", "node_ids"), ("vesc", "controller_ids"), ("canopen", "node_ids")):
        text = mission(setting("stream", "protocol", f'"{proto}"')) + \
            f"\n[stream.{proto}]\n{key} = [1, 2]\n".encode()
        cases.append(Case(f"plan-{proto}-ids-short", ("plan", "{d}/m.toml", "-o", "{d}/t.npz"),
                          {"m.toml": text}, needles=("{d}/m.toml", f"stream.{proto}.{key}")))
    return cases


# --------------------------------------------------------------------------- files that are not missions

def file_cases() -> list[Case]:
    cases = []
    bad_files = {
        "empty": (b"", ""),
        "binary-garbage": (bytes(range(256)) * 4, ""),
        "non-utf8": (mission().replace(b'"m"', b'"\xe9"'), "UTF-8"),
        "latin1-comment": (b"# \xe9t\xe9\n" + mission(), "UTF-8"),
        "utf16": (mission().decode().encode("utf-16"), ""),
        "nul-bytes": (mission() + b"\x00\x00", ""),
        "json": (json.dumps({"robot": {}}).encode(), ""),
        "csv": (b"t,x,y\n0,0,0\n", ""),
        "toml-syntax": (mission() + b"\nx = = 1\n", ""),
        "duplicate-key": (mission().replace(b"d2 = 0.3", b"d1 = 0.4"), ""),
        "duplicate-table": (mission() + b"\n[robot]\nkind = \"omni4\"\n", ""),
        "only-comment": (b"# nothing here\n", ""),
        "zip": (_zip_bytes({"a.txt": b"hi"}), ""),
        # the parser's stack runs out (RecursionError) before any key is read
        "nested-arrays-3000": (b"a = " + b"[" * 3000 + b"]" * 3000 + b"\n" + mission(), "nests"),
        "nested-tables-3000": (b"a = " + b"{b = " * 3000 + b"1" + b"}" * 3000 + b"\n" + mission(),
                               "nests"),
        "nested-value-900": (mission().replace(b"x = 0.5", b"x = " + b"[" * 900 + b"1" + b"]" * 900),
                             "nests"),
    }
    for name, (data, needle) in bad_files.items():
        for command, argv in (("plan", ("plan", "{d}/m.toml", "-o", "{d}/t.npz")),
                              ("plot", ("plot", "{d}/m.toml", "-o", "{d}/f.png"))):
            cases.append(Case(f"{command}-file-{name}", argv, {"m.toml": data},
                              needles=("{d}/m.toml",) + ((needle,) if needle else ())))
    for command, argv in (("plan", ("plan", "{d}/m.toml", "-o", "{d}/t.npz")),
                          ("plot", ("plot", "{d}/m.toml", "-o", "{d}/f.png")),
                          ("info", ("info", "{d}/m.toml")),
                          ("export", ("export", "{d}/m.toml", "--format", "csv", "-o", "{d}/o.csv")),
                          ("stream", ("stream", "{d}/m.toml", "--dry-run", "--quiet"))):
        sub = command == "stream"
        cases.append(Case(f"{command}-input-is-directory", argv, {"m.toml": DIR},
                          needles=("{d}/m.toml",), subprocess=sub))
        cases.append(Case(f"{command}-input-missing", argv, {}, needles=("{d}/m.toml",),
                          subprocess=sub))
    # inputs are regular files: a FIFO would block the command until a writer came (forever);
    # an empty name names the argument
    for command, argv, what in (
            ("plan", ("plan", "{d}/m.toml", "-o", "{d}/t.npz"), "mission"),
            ("plot", ("plot", "{d}/m.toml", "-o", "{d}/f.png"), "mission or table"),
            ("info", ("info", "{d}/m.toml"), "table"),
            ("export", ("export", "{d}/m.toml", "--format", "csv", "-o", "{d}/o.csv"), "table"),
            ("stream", ("stream", "{d}/m.toml", "--dry-run", "--quiet"), "mission or table")):
        cases.append(Case(f"{command}-input-is-fifo", argv, {"m.toml": _fifo},
                          needles=("{d}/m.toml", "FIFO"), subprocess=True))
        empty = tuple("" if a == "{d}/m.toml" else a for a in argv)
        cases.append(Case(f"{command}-input-empty-name", empty, {},
                          needles=(f"the {what} file name is empty",), subprocess=command == "stream"))
    cases.append(Case("plan-input-dev-zero", ("plan", "/dev/zero", "-o", "{d}/t.npz"), {},
                      needles=("/dev/zero", "character device")))
    # a mission renamed / the wrong kind of file where a table is expected
    cases += [
        Case("info-of-toml", ("info", "{d}/m.toml"), {"m.toml": mission()}, needles=("{d}/m.toml",)),
        Case("export-of-toml", ("export", "{d}/m.toml", "--format", "csv", "-o", "{d}/o.csv"),
             {"m.toml": mission()}, needles=("{d}/m.toml",)),
        Case("info-of-toml-renamed-npz", ("info", "{d}/t.npz"), {"t.npz": mission()},
             needles=("{d}/t.npz",)),
        Case("stream-of-csv", ("stream", "{d}/t.csv", "--dry-run", "--quiet"),
             {"t.csv": b"t,x\n0,0\n"}, needles=("{d}/t.csv",), subprocess=True),
        Case("stream-of-h", ("stream", "{d}/t.h", "--dry-run", "--quiet"),
             {"t.h": b"#define X 1\n"}, needles=("{d}/t.h",), subprocess=True),
        Case("stream-of-empty", ("stream", "{d}/t.npz", "--dry-run", "--quiet"),
             {"t.npz": b""}, needles=("{d}/t.npz",), subprocess=True),
        Case("plot-of-csv", ("plot", "{d}/t.csv", "-o", "{d}/f.png"), {"t.csv": b"t,x\n0,0\n"},
             needles=("{d}/t.csv",)),
        Case("plan-of-npz", ("plan", "{d}/t.npz", "-o", "{d}/u.npz"), {"t.npz": _table_maker()},
             needles=("{d}/t.npz",)),
        Case("plan-of-npz-named-toml", ("plan", "{d}/m.toml", "-o", "{d}/u.npz"),
             {"m.toml": _table_maker()}, needles=("{d}/m.toml",)),
    ]
    return cases


def _fifo(path: Path, good: bytes) -> None:
    os.mkfifo(path)


def _symlink(target: str) -> Callable[[Path, bytes], None]:
    return lambda path, good: path.symlink_to(target)


def _zip_bytes(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for name, data in members.items():
            zf.writestr(name, data)
    return buf.getvalue()


def _table_maker(change: Callable[[dict, dict], None] | None = None,
                 raw: Callable[[bytes], bytes] | None = None) -> Callable[[Path, bytes], None]:
    """A table file: the good one with arrays/meta changed by ``change(arrays, meta)``, or its
    bytes changed by ``raw``."""
    def make(path: Path, good: bytes) -> None:
        if raw is not None:
            path.write_bytes(raw(good))
            return
        with np.load(io.BytesIO(good), allow_pickle=False) as npz:
            arrays = {name: npz[name] for name in npz.files}
        meta = json.loads(str(arrays.pop("meta")))
        if change is not None:
            change(arrays, meta)
        buf = io.BytesIO()
        np.savez(buf, meta=np.array(json.dumps(meta)), **arrays)
        path.write_bytes(buf.getvalue())
    return make


def _set(d: dict, dotted: str, value) -> None:
    keys = dotted.split(".")
    for k in keys[:-1]:
        d = d[k]
    d[keys[-1]] = value


def table_cases() -> list[Case]:
    def meta_edit(dotted: str, value) -> Callable[[dict, dict], None]:
        return lambda arrays, meta: _set(meta, dotted, value)

    def array_edit(fn: Callable[[dict], None]) -> Callable[[dict, dict], None]:
        return lambda arrays, meta: fn(arrays)

    def set_nan(arrays: dict, name: str) -> None:
        a = arrays[name].copy()
        a.flat[len(a.flat) // 2] = np.nan
        arrays[name] = a

    def corrupt_wheel(arrays: dict) -> None:
        a = arrays["wheel"].copy()
        a[len(a) // 2, 0] += 1.0
        arrays["wheel"] = a

    tables: dict[str, tuple[Callable, str]] = {
        "truncated": (_table_maker(raw=lambda b: b[: len(b) // 2]), ""),
        "truncated-header": (_table_maker(raw=lambda b: b[:10]), ""),
        "zip-not-npz": (_table_maker(raw=lambda b: _zip_bytes({"readme.txt": b"hello"})), ""),
        "zip-with-bad-npy": (_table_maker(raw=lambda b: _zip_bytes({"t.npy": b"garbage",
                                                                    "meta.npy": b"x"})), ""),
        "bit-flip": (_table_maker(raw=lambda b: b[:200] + bytes([b[200] ^ 0xFF]) + b[201:]), ""),
        "bit-flip-late": (_table_maker(raw=lambda b: _flip(b, len(b) * 3 // 4)), ""),
        "bit-flip-meta": (_table_maker(raw=lambda b: _flip(b, _members_end(b) - 40)), ""),
        "byte-zeroed-directory": (_table_maker(raw=lambda b: b[:-30] + bytes(30)), ""),
        "bare-npy": (_table_maker(raw=lambda b: _npy(np.zeros(3))), ""),
        "missing-wheel": (_table_maker(array_edit(lambda a: a.pop("wheel"))), "wheel"),
        "missing-t": (_table_maker(array_edit(lambda a: a.pop("t"))), "'t'"),
        "missing-meta": (_table_maker(raw=lambda b: _strip_meta(b)), "meta"),
        "wheel-float32": (_table_maker(array_edit(
            lambda a: a.update(wheel=a["wheel"].astype(np.float32)))), "wheel"),
        "wheel-int": (_table_maker(array_edit(
            lambda a: a.update(wheel=a["wheel"].astype(np.int64)))), "wheel"),
        "wheel-1d": (_table_maker(array_edit(
            lambda a: a.update(wheel=a["wheel"][:, 0].copy()))), "wheel"),
        "wheel-nan": (_table_maker(array_edit(lambda a: set_nan(a, "wheel"))), ""),
        "x-nan": (_table_maker(array_edit(lambda a: set_nan(a, "x"))), ""),
        "t-nan": (_table_maker(array_edit(lambda a: set_nan(a, "t"))), ""),
        "wheel-inf": (_table_maker(array_edit(
            lambda a: a.update(wheel=np.full_like(a["wheel"], np.inf)))), ""),
        "wheel-object": (_table_maker(raw=lambda b: _with_object_array(b)), "wheel"),
        "t-short": (_table_maker(array_edit(lambda a: a.update(t=a["t"][:-1].copy()))), "'t'"),
        "crc-mismatch": (_table_maker(array_edit(corrupt_wheel)), "crc32"),
        "segment-float": (_table_maker(array_edit(
            lambda a: a.update(segment=a["segment"].astype(float)))), "segment"),
        "meta-not-json": (_table_maker(raw=lambda b: _replace_meta(b, "{not json")), "meta"),
        "meta-list": (_table_maker(raw=lambda b: _replace_meta(b, "[1, 2]")), "meta"),
        "meta-number-array": (_table_maker(raw=lambda b: _replace_meta(b, None)), "meta"),
        "meta-empty": (_table_maker(raw=lambda b: _replace_meta(b, "{}")), "meta"),
        "meta-nan-json": (_table_maker(raw=lambda b: _replace_meta_value(b, "rate_hz", "NaN")), "rate_hz"),
        "meta-format": (_table_maker(meta_edit("format", "other")), "meta.format"),
        "meta-version": (_table_maker(meta_edit("format_version", 99)), "meta.format_version"),
        "meta-version-bool": (_table_maker(meta_edit("format_version", True)), "meta.format_version"),
        "meta-rate-zero": (_table_maker(meta_edit("rate_hz", 0)), "rate_hz"),
        "meta-rate-negative": (_table_maker(meta_edit("rate_hz", -200)), "rate_hz"),
        "meta-rate-string": (_table_maker(meta_edit("rate_hz", "200")), "rate_hz"),
        "meta-rate-huge": (_table_maker(meta_edit("rate_hz", 1e300)), "rate_hz"),
        "meta-rate-other": (_table_maker(meta_edit("rate_hz", 100)), "rate_hz"),
        "meta-rows-wrong": (_table_maker(meta_edit("rows", 3)), "rows"),
        "meta-rows-string": (_table_maker(meta_edit("rows", "many")), "rows"),
        "meta-n-wheels": (_table_maker(meta_edit("n_wheels", 4)), "wheel"),
        "meta-scale-zero": (_table_maker(meta_edit("scale_radps_per_lsb", 0)), "scale"),
        "meta-scale-negative": (_table_maker(meta_edit("scale_radps_per_lsb", -0.01)), "scale"),
        "meta-crc-string": (_table_maker(meta_edit("crc32", "abc")), "crc32"),
        "meta-crc-missing": (_table_maker(lambda a, m: m.pop("crc32")), "crc32"),
        "meta-robot-missing": (_table_maker(lambda a, m: m.pop("robot")), "robot"),
        "meta-robot-kind": (_table_maker(meta_edit("robot.kind", "tank")), "robot.kind"),
        "meta-robot-radius-zero": (_table_maker(meta_edit("robot.wheel_radius_m", 0)), "wheel_radius"),
        "meta-robot-radius-negative": (_table_maker(meta_edit("robot.wheel_radius_m", -1)), "wheel_radius"),
        "meta-robot-max-speed-zero": (_table_maker(meta_edit("robot.max_wheel_speed_radps", 0)),
                                      "max_wheel_speed"),
        "meta-robot-max-accel-negative": (_table_maker(meta_edit("robot.max_wheel_accel_radps2", -5)),
                                          "max_wheel_accel"),
        "meta-robot-gear-zero": (_table_maker(meta_edit("robot.gear_ratio", 0)), "gear_ratio"),
        "meta-robot-angles-short": (_table_maker(meta_edit("robot.wheel_angles_rad", [0.0, 1.0])),
                                    "wheel"),
        "meta-robot-directions-bad": (_table_maker(meta_edit("robot.directions", [5, 5, 5])),
                                      "directions"),
        "meta-robot-unknown-field": (_table_maker(meta_edit("robot.colour", "red")), "robot.colour"),
        "meta-stream-protocol": (_table_maker(meta_edit("stream.protocol", "ethercat")), "protocol"),
        "meta-stream-base-id": (_table_maker(meta_edit("stream.base_id", -5)), "base_id"),
        "meta-stream-rate-zero": (_table_maker(meta_edit("stream.rate_hz", 0)), "rate_hz"),
        "meta-segments-not-list": (_table_maker(meta_edit("segments", 5)), "segments"),
        "meta-segments-bad-item": (_table_maker(lambda a, m: m["segments"].__setitem__(0, 7)),
                                   "segments[0]"),
        "meta-segment-duration-negative": (_table_maker(
            lambda a, m: m["segments"][0].__setitem__("duration_s", -1.0)), "segments[0]"),
        "meta-source-number": (_table_maker(meta_edit("source", 5)), "source"),
    }
    cases = []
    commands = {
        "info": ("info", "{d}/t.npz"),
        "export-csv": ("export", "{d}/t.npz", "--format", "csv", "-o", "{d}/o.csv"),
        "export-bin": ("export", "{d}/t.npz", "--format", "bin", "-o", "{d}/o.bin"),
        "export-h": ("export", "{d}/t.npz", "--format", "c-header", "-o", "{d}/o.h"),
        "plot": ("plot", "{d}/t.npz", "-o", "{d}/f.png"),
        "stream": ("stream", "{d}/t.npz", "--dry-run", "--quiet"),
    }
    for name, (maker, needle) in tables.items():
        for command, argv in commands.items():
            # every table case through info; the cheap format ones through everything
            if command != "info" and name not in EVERY_COMMAND_TABLES:
                continue
            cases.append(Case(f"{command}-table-{name}", argv, {"t.npz": maker},
                              needles=("{d}/t.npz",) + ((needle,) if needle else ()),
                              subprocess=command == "stream" and name == "truncated"))
    return cases


EVERY_COMMAND_TABLES = {"truncated", "zip-not-npz", "missing-wheel", "wheel-nan", "crc-mismatch",
                        "meta-not-json", "meta-rate-zero", "meta-robot-radius-zero",
                        "meta-scale-zero", "meta-robot-kind"}


def _members_end(data: bytes) -> int:
    """Where the last member's compressed data ends (the central directory starts)."""
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        last = max(zf.infolist(), key=lambda i: i.header_offset)
        return last.header_offset + 30 + len(last.filename) + len(last.extra) + last.compress_size


def _flip(data: bytes, offset: int) -> bytes:
    return data[:offset] + bytes([data[offset] ^ 0x01]) + data[offset + 1:]


def _npy(array: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, array)
    return buf.getvalue()


def _members(good: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(good)) as zf:
        return {name: zf.read(name) for name in zf.namelist()}


def _strip_meta(good: bytes) -> bytes:
    return _zip_bytes({k: v for k, v in _members(good).items() if k != "meta.npy"})


def _replace_meta(good: bytes, text: str | None) -> bytes:
    members = _members(good)
    members["meta.npy"] = _npy(np.array(text) if text is not None else np.arange(3))
    return _zip_bytes(members)


def _replace_meta_value(good: bytes, key: str, literal: str) -> bytes:
    members = _members(good)
    meta = json.loads(str(np.load(io.BytesIO(members["meta.npy"]), allow_pickle=False)))
    meta[key] = "@@"
    members["meta.npy"] = _npy(np.array(json.dumps(meta).replace('"@@"', literal)))
    return _zip_bytes(members)


def _with_object_array(good: bytes) -> bytes:
    members = _members(good)
    buf = io.BytesIO()
    np.save(buf, np.array([{"a": 1}], dtype=object), allow_pickle=True)
    members["wheel.npy"] = buf.getvalue()
    return _zip_bytes(members)


# --------------------------------------------------------------------------- command lines

def cli_cases() -> list[Case]:
    m = {"m.toml": mission()}
    t = {"t.npz": _table_maker()}
    plan = ("plan", "{d}/m.toml", "-o", "{d}/t.npz")
    cases = [
        # argparse: unknown options, missing values, wrong choices
        Case("plan-unknown-option", (*plan, "--bogus"), m, needles=("--bogus",)),
        Case("plan-missing-output", ("plan", "{d}/m.toml"), m, needles=("-o",)),
        Case("plan-output-without-value", ("plan", "{d}/m.toml", "-o"), m, needles=("-o",)),
        Case("plan-no-arguments", ("plan",), needles=("mission",)),
        Case("plan-two-missions", (*plan, "{d}/m.toml"), m, needles=("{d}/m.toml",)),
        Case("no-command", (), needles=("COMMAND",)),
        Case("unknown-command", ("planx",), needles=("planx",)),
        Case("plan-rate-string", (*plan, "--rate", "fast"), m, needles=("--rate",)),
        Case("plan-rate-empty", (*plan, "--rate", ""), m, needles=("--rate",)),
        Case("plan-rate-missing-value", (*plan, "--rate"), m, needles=("--rate",)),
        Case("plan-rate-negative", (*plan, "--rate", "-100"), m, needles=("--rate",)),
        Case("plan-rate-hex", (*plan, "--rate", "0x10"), m, needles=("--rate",)),
        Case("plan-rate-nan", (*plan, "--rate", "nan"), m, needles=("--rate",)),
        Case("plan-max-rows-string", (*plan, "--max-rows", "lots"), m, needles=("--max-rows",)),
        Case("plan-max-rows-zero", (*plan, "--max-rows", "0"), m, needles=("--max-rows",)),
        Case("plan-max-rows-float", (*plan, "--max-rows", "1e6"), m, needles=("--max-rows",)),
        Case("plan-max-rows-small", (*plan, "--max-rows", "10"), m, needles=("--max-rows",)),
        Case("plan-segments-unknown", (*plan, "--segments", "some"), m, needles=("--segments",)),
        Case("plan-output-missing-dir", ("plan", "{d}/m.toml", "-o", "{d}/no/t.npz"), m,
             needles=("{d}/no/t.npz",)),
        Case("plan-output-is-input", ("plan", "{d}/m.toml", "-o", "{d}/m.toml"), m,
             needles=("{d}/m.toml",)),
        Case("plan-output-is-dir", ("plan", "{d}/m.toml", "-o", "{d}/out"), {**m, "out": DIR},
             needles=("{d}/out",)),
        Case("plan-output-empty", ("plan", "{d}/m.toml", "-o", ""), m, needles=("-o",)),
        Case("plan-output-dev-null-dir", ("plan", "{d}/m.toml", "-o", "/dev/null/t.npz"), m,
             needles=("/dev/null/t.npz",)),
        Case("plan-output-under-a-file", ("plan", "{d}/m.toml", "-o", "{d}/m.toml/t.npz"), m,
             needles=("{d}/m.toml/t.npz",)),
        Case("plan-output-name-too-long", ("plan", "{d}/m.toml", "-o", "{d}/" + "a" * 300 + ".npz"),
             m, needles=("a" * 300,)),
        Case("plan-output-symlink-loop", ("plan", "{d}/m.toml", "-o", "{d}/loop1"),
             {**m, "loop1": _symlink("loop2"), "loop2": _symlink("loop1")}, needles=("{d}/loop1",)),
        Case("plan-input-symlink-loop", ("plan", "{d}/loop1", "-o", "{d}/t.npz"),
             {"loop1": _symlink("loop2"), "loop2": _symlink("loop1")}, needles=("{d}/loop1",)),
        Case("plan-input-dangling-symlink", ("plan", "{d}/m.toml", "-o", "{d}/t.npz"),
             {"m.toml": _symlink("gone.toml")}, needles=("{d}/m.toml",)),
        Case("plan-output-sysfs", ("plan", "{d}/m.toml", "-o", "/sys/omnistream-t.npz"), m,
             needles=("/sys/omnistream-t.npz",)),
        Case("export-output-name-too-long",
             ("export", "{d}/t.npz", "--format", "csv", "-o", "{d}/" + "b" * 300 + ".csv"), t,
             needles=("b" * 300,)),
        Case("examples-output-name-too-long", ("examples", "table3", "-o", "{d}/" + "c" * 300),
             needles=("c" * 300,)),
        Case("plan-output-proc", ("plan", "{d}/m.toml", "-o", "/proc/version"), m,
             needles=("/proc/version",)),
        Case("plan-output-sys-dir", ("plan", "{d}/m.toml", "-o", "/proc/omnistream-t.npz"), m,
             needles=("/proc/omnistream-t.npz",)),
        Case("export-format-unknown", ("export", "{d}/t.npz", "--format", "xml", "-o", "{d}/o.xml"),
             t, needles=("--format",)),
        Case("export-format-missing", ("export", "{d}/t.npz", "-o", "{d}/o.csv"), t,
             needles=("--format",)),
        Case("export-output-is-input", ("export", "{d}/t.npz", "--format", "bin", "-o", "{d}/t.npz"),
             t, needles=("{d}/t.npz",)),
        Case("export-output-missing-dir",
             ("export", "{d}/t.npz", "--format", "csv", "-o", "{d}/no/o.csv"), t,
             needles=("{d}/no/o.csv",)),
        Case("export-output-is-dir", ("export", "{d}/t.npz", "--format", "csv", "-o", "{d}"), t,
             needles=("{d}",)),
        Case("info-unknown-option", ("info", "{d}/t.npz", "--rate", "5"), t, needles=("--rate",)),
        Case("info-no-table", ("info",), needles=("TABLE",)),
        Case("examples-unknown", ("examples", "table9"), needles=("table9",)),
        Case("examples-unknown-with-output", ("examples", "nope", "-o", "{d}/m.toml"),
             needles=("nope",)),
        Case("examples-output-missing-dir", ("examples", "table3", "-o", "{d}/no/m.toml"),
             needles=("{d}/no/m.toml",)),
        Case("examples-output-is-dir", ("examples", "table3", "-o", "{d}/out"), {"out": DIR},
             needles=("{d}/out",)),
        Case("examples-output-exists", ("examples", "table3", "-o", "{d}/m.toml"), m,
             needles=("{d}/m.toml", "--force")),
        Case("examples-output-without-name", ("examples", "-o", "{d}/m.toml"), needles=("-o",)),
        Case("examples-path-traversal", ("examples", "../__init__"), needles=("../__init__",)),
        Case("examples-name-with-suffix", ("examples", "table3.toml", "-o", "{d}/x.toml"),
             needles=("table3.toml",)),
        Case("plot-output-is-input", ("plot", "{d}/m.toml", "-o", "{d}/m.toml"), m,
             needles=("{d}/m.toml",)),
        Case("plot-output-missing-dir", ("plot", "{d}/m.toml", "-o", "{d}/no/f.png"), m,
             needles=("{d}/no/f.png",)),
        Case("plot-output-pdf", ("plot", "{d}/m.toml", "-o", "{d}/f.pdf"), m, needles=("{d}/f.pdf",)),
        Case("plot-output-svg-split", ("plot", "{d}/m.toml", "-o", "{d}/f.svg", "--split"), m,
             needles=("{d}/f.svg",)),
        Case("plot-output-no-suffix", ("plot", "{d}/m.toml", "-o", "{d}/fig"), m,
             needles=("{d}/fig",)),
        # an output's suffix says its format: refused when it says another one (or none)
        Case("plan-output-csv", ("plan", "{d}/m.toml", "-o", "{d}/table.csv"), m,
             needles=("{d}/table.csv", "-o", ".npz", "table.npz")),
        Case("plan-output-no-suffix", ("plan", "{d}/m.toml", "-o", "{d}/table"), m,
             needles=("{d}/table", "table.npz")),
        Case("plan-output-npy", ("plan", "{d}/m.toml", "-o", "{d}/t.npy"), m, needles=("t.npz",)),
        Case("export-csv-named-bin", ("export", "{d}/t.npz", "--format", "csv", "-o", "{d}/o.bin"),
             t, needles=("{d}/o.bin", "o.csv", "--format bin")),
        Case("export-bin-named-h", ("export", "{d}/t.npz", "--format", "bin", "-o", "{d}/o.h"), t,
             needles=("{d}/o.h", "o.bin", "--format c-header")),
        Case("export-c-header-named-txt", ("export", "{d}/t.npz", "--format", "c-header", "-o",
                                           "{d}/o.txt"), t, needles=("{d}/o.txt", "o.h")),
        Case("export-csv-no-suffix", ("export", "{d}/t.npz", "--format", "csv", "-o", "{d}/dump"), t,
             needles=("{d}/dump", "dump.csv")),

        Case("plot-rate-string", ("plot", "{d}/m.toml", "-o", "{d}/f.png", "--rate", "x"), m,
             needles=("--rate",)),
        Case("plot-rate-on-table", ("plot", "{d}/t.npz", "-o", "{d}/f.png", "--rate", "100"), t,
             needles=("--rate",)),
        Case("plot-scale-time-on-table", ("plot", "{d}/t.npz", "-o", "{d}/f.png", "--scale-time"),
             t, needles=("--scale-time",)),
        Case("examples-force-without-name", ("examples", "--force"), needles=("--force",)),
        Case("plot-max-rows-small", ("plot", "{d}/m.toml", "-o", "{d}/f.png", "--max-rows", "5"), m,
             needles=("--max-rows",)),
        Case("demo-rate-string", ("demo", "--rate", "abc"), needles=("--rate",)),
        Case("demo-rate-zero", ("demo", "--rate", "0"), needles=("--rate",)),
        Case("demo-rate-below-watchdog", ("demo", "--rate", "50"), needles=("--rate",)),
        Case("demo-rate-too-high", ("demo", "--rate", "25000"), needles=("--rate",)),
        Case("examples-empty-name", ("examples", ""), needles=("examples",)),
        Case("plan-stdin-dash", ("plan", "-", "-o", "{d}/t.npz"), needles=("-",)),
        Case("plot-without-matplotlib", ("plot", "{d}/m.toml", "-o", "{d}/f.png"),
             {**m, "shim": DIR, "shim/matplotlib": DIR,
              "shim/matplotlib/__init__.py": b"raise ImportError('No module named matplotlib')\n"},
             needles=("matplotlib", "pip install"),
             env={"PYTHONPATH": "{d}/shim" + os.pathsep + str(REPO), "PYTHONDONTWRITEBYTECODE": "1"}),
        Case("plot-table-without-matplotlib", ("plot", "{d}/t.npz", "-o", "{d}/f.png"),
             {**t, "shim": DIR, "shim/matplotlib": DIR,
              "shim/matplotlib/__init__.py": b"raise ImportError('No module named matplotlib')\n"},
             needles=("matplotlib",),
             env={"PYTHONPATH": "{d}/shim" + os.pathsep + str(REPO), "PYTHONDONTWRITEBYTECODE": "1"}),
        Case("plot-feedback-of-table-csv", ("plot", "--feedback", "{d}/t.csv", "-o", "{d}/f.png"),
             {"t.csv": b"# units: t s\nt,x\n0,0\n"}, needles=("{d}/t.csv", "header")),
        Case("plot-feedback-bad-row", ("plot", "--feedback", "{d}/f.csv", "-o", "{d}/f.png"),
             {"f.csv": b"t,cmd_w0,meas_w0,x,y,theta,plan_x,plan_y,plan_theta\n0,1,2\n"},
             needles=("{d}/f.csv", "line 2")),
        Case("plot-feedback-fifo", ("plot", "--feedback", "{d}/f.csv", "-o", "{d}/f.png"),
             {"f.csv": _fifo}, needles=("{d}/f.csv", "FIFO")),
        Case("plot-feedback-missing", ("plot", "--feedback", "{d}/f.csv", "-o", "{d}/f.png"),
             needles=("{d}/f.csv",)),
        Case("plot-feedback-with-mission", ("plot", "{d}/m.toml", "--feedback", "{d}/f.csv", "-o",
                                            "{d}/f.png"), {**m, "f.csv": b"t\n"},
             needles=("--feedback", "MISSION.toml")),
        Case("plot-nothing", ("plot", "-o", "{d}/f.png"), needles=("--feedback",)),
        Case("plot-feedback-without-matplotlib", ("plot", "--feedback", "{d}/f.csv", "-o",
                                                  "{d}/f.png"),
             {"f.csv": b"t\n", "shim": DIR, "shim/matplotlib": DIR,
              "shim/matplotlib/__init__.py": b"raise ImportError('No module named matplotlib')\n"},
             needles=("matplotlib",),
             env={"PYTHONPATH": "{d}/shim" + os.pathsep + str(REPO), "PYTHONDONTWRITEBYTECODE": "1"}),
        Case("demo-max-skipped-negative", ("demo", "--max-skipped", "-1"), needles=("--max-skipped",)),
        Case("demo-max-skipped-string", ("demo", "--max-skipped", "x"), needles=("--max-skipped",)),
        Case("demo-spin-negative", ("demo", "--spin-us", "-5"), needles=("--spin-us",)),
        Case("demo-spin-string", ("demo", "--spin-us", "abc"), needles=("--spin-us",)),
        Case("demo-spin-huge", ("demo", "--spin-us", "1e12"), needles=("--spin-us",)),
        Case("demo-unknown-option", ("demo", "--dry-run"), needles=("--dry-run",)),
        Case("demo-positional", ("demo", "table3"), needles=("table3",)),
    ]
    return cases


def stream_cases() -> list[Case]:
    m = {"m.toml": mission()}
    t = {"t.npz": _table_maker()}
    dry = ("stream", "{d}/t.npz", "--dry-run", "--quiet")
    real = ("stream", "{d}/t.npz", "--quiet")
    cases = [
        Case("stream-no-link", real, t, needles=("--interface", "--serial")),
        Case("stream-serial-missing-device", (*real, "--serial", "{d}/ttyNONE"), t, code=1,
             needles=("{d}/ttyNONE",)),
        Case("stream-serial-regular-file", (*real, "--serial", "{d}/m.toml"), {**t, **m},
             needles=("{d}/m.toml",)),
        Case("stream-serial-directory", (*real, "--serial", "{d}"), t, needles=("{d}",)),
        Case("stream-serial-empty", (*real, "--serial", ""), t, needles=("--serial",)),
        Case("stream-serial-dev-null", (*real, "--serial", "/dev/null"), t,
             needles=("--serial", "/dev/null")),
        Case("stream-serial-symlink-loop", (*real, "--serial", "{d}/loop1"),
             {**t, "loop1": _symlink("loop2"), "loop2": _symlink("loop1")}, code=1,
             needles=("{d}/loop1",)),
        Case("stream-bitrate-classic-on-bus", (*real, "--interface", "virtual", "--channel", "x",
                                               "--bitrate", "5000000"), t, needles=("--bitrate",)),
        Case("stream-dry-run-odrive", (*dry, "--protocol", "odrive"), t, needles=("--protocol",)),
        Case("stream-serial-bad-url", (*real, "--serial", "nope://x"), t, needles=("--serial",)),
        Case("stream-baud-zero", (*real, "--serial", "loop://", "--baud", "0"), t,
             needles=("--baud",)),
        Case("stream-baud-negative", (*real, "--serial", "loop://", "--baud", "-1"), t,
             needles=("--baud",)),
        Case("stream-baud-string", (*real, "--serial", "loop://", "--baud", "abc"), t,
             needles=("--baud",)),
        Case("stream-baud-float", (*real, "--serial", "loop://", "--baud", "115200.5"), t,
             needles=("--baud",)),
        Case("stream-baud-without-serial", (*real, "--interface", "virtual", "--baud", "115200"), t,
             needles=("--baud",)),
        Case("stream-interface-unknown", (*real, "--interface", "nosuchbus", "--channel", "x"), t,
             needles=("--interface",)),
        Case("stream-interface-empty", (*real, "--interface", ""), t, needles=("--interface",)),
        Case("stream-channel-without-interface", (*real, "--channel", "vcan0"), t,
             needles=("--channel", "--interface")),
        Case("stream-bitrate-classic-5M", (*dry, "--bitrate", "5000000"), t, needles=("--bitrate",)),
        Case("stream-bitrate-zero", (*dry, "--bitrate", "0"), t, needles=("--bitrate",)),
        Case("stream-bitrate-negative", (*dry, "--bitrate", "-1"), t, needles=("--bitrate",)),
        Case("stream-bitrate-string", (*dry, "--bitrate", "fast"), t, needles=("--bitrate",)),
        Case("stream-bitrate-float", (*dry, "--bitrate", "500000.5"), t, needles=("--bitrate",)),
        Case("stream-bitrate-with-serial", (*real, "--serial", "loop://", "--bitrate", "500000"), t,
             needles=("--bitrate",)),
        Case("stream-interface-and-serial",
             (*real, "--interface", "virtual", "--channel", "x", "--serial", "loop://"), t,
             needles=("--serial",)),
        Case("stream-log-directory", (*dry, "--log", "{d}"), t, needles=("{d}",)),
        Case("stream-log-directory-named-log", (*dry, "--log", "{d}/x.log"), {**t, "x.log": DIR},
             needles=("{d}/x.log",)),
        Case("stream-log-missing-dir", (*dry, "--log", "{d}/no/run.log"), t,
             needles=("{d}/no/run.log",)),
        Case("stream-log-empty", (*dry, "--log", ""), t, needles=("--log",)),
        Case("stream-log-dev-full", (*dry, "--log", "/dev/full"), t, needles=("/dev/full",)),
        Case("stream-log-unknown-suffix", (*dry, "--log", "{d}/run.xyz"), t, needles=("--log",)),
        Case("stream-log-is-input", (*dry, "--log", "{d}/t.npz"), t, needles=("{d}/t.npz",)),
        Case("stream-log-is-input-mission", ("stream", "{d}/m.log", "--dry-run", "--quiet", "--log",
                                             "{d}/m.log"), {"m.log": mission()},
             needles=("{d}/m.log",)),
        Case("stream-serial-and-dry-run", (*dry, "--serial", "loop://"), t, needles=("--serial",)),
        Case("stream-dry-run-interface-without-channel", (*dry, "--interface", "socketcan"), t,
             needles=("--interface",)),
        Case("stream-dry-run-pcan", (*dry, "--interface", "pcan", "--channel", "PCAN_USBBUS1"), t,
             needles=("--interface",)),
        Case("stream-log-with-serial", (*real, "--serial", "loop://", "--log", "{d}/run.log"), t,
             needles=("--log",)),
        Case("stream-protocol-unknown", (*dry, "--protocol", "ethercat"), t, needles=("--protocol",)),
        Case("stream-protocol-upper", (*dry, "--protocol", "NATIVE"), t, needles=("--protocol",)),
        Case("stream-protocol-odrive-on-serial",
             (*real, "--serial", "loop://", "--protocol", "odrive"), t, needles=("--protocol",)),
        Case("stream-base-id-negative", (*dry, "--base-id", "-1"), t, needles=("--base-id",)),
        Case("stream-base-id-huge", (*dry, "--base-id", "0x800"), t, needles=("--base-id",)),
        Case("stream-base-id-string", (*dry, "--base-id", "abc"), t, needles=("--base-id",)),
        Case("stream-base-id-float", (*dry, "--base-id", "1.5"), t, needles=("--base-id",)),
        Case("stream-rate-on-table", (*dry, "--rate", "100"), t, needles=("--rate",)),
        Case("stream-rate-string", ("stream", "{d}/m.toml", "--dry-run", "--quiet", "--rate", "x"),
             m, needles=("--rate",)),
        Case("stream-send-timeout-zero", (*dry, "--send-timeout-ms", "0"), t,
             needles=("--send-timeout-ms",)),
        Case("stream-send-timeout-negative", (*dry, "--send-timeout-ms", "-5"), t,
             needles=("--send-timeout-ms",)),
        Case("stream-send-timeout-string", (*dry, "--send-timeout-ms", "x"), t,
             needles=("--send-timeout-ms",)),
        Case("stream-send-timeout-nan", (*dry, "--send-timeout-ms", "nan"), t,
             needles=("--send-timeout-ms",)),
        Case("stream-max-skipped-negative", (*dry, "--max-skipped", "-1"), t,
             needles=("--max-skipped",)),
        Case("stream-max-skipped-string", (*dry, "--max-skipped", "many"), t,
             needles=("--max-skipped",)),
        Case("stream-spin-negative", (*dry, "--spin-us", "-1"), t, needles=("--spin-us",)),
        Case("stream-spin-nan", (*dry, "--spin-us", "nan"), t, needles=("--spin-us",)),
        Case("stream-spin-inf", (*dry, "--spin-us", "inf"), t, needles=("--spin-us",)),
        Case("stream-max-skipped-float", (*dry, "--max-skipped", "1.5"), t,
             needles=("--max-skipped",)),
        Case("stream-base-id-past-block", (*dry, "--base-id", "0x7F9"), t, needles=("--base-id",)),
        Case("stream-baud-exponent", (*real, "--serial", "loop://", "--baud", "1e6"), t,
             needles=("--baud",)),
        Case("stream-bitrate-hex-huge", (*dry, "--bitrate", "0xFFFFFFFF"), t, needles=("--bitrate",)),
        Case("stream-max-rows-string", ("stream", "{d}/m.toml", "--dry-run", "--quiet",
                                        "--max-rows", "x"), m, needles=("--max-rows",)),
        Case("stream-unknown-option", (*dry, "--fast"), t, needles=("--fast",)),
        Case("stream-interface-socketcan-missing", (*real, "--interface", "socketcan",
                                                    "--channel", "nosuchcan0"), t, code=1,
             needles=("nosuchcan0",)),
    ]
    for c in cases:  # the ones that open a real device or bus also as a process of their own
        object.__setattr__(c, "subprocess", any(word in c.id for word in AS_PROCESS))
    return cases


AS_PROCESS = ("serial", "socketcan", "log", "no-link", "interface-unknown", "classic")


def firmware_cases() -> list[Case]:
    busload = ("busload",)
    cases = [
        Case("fw-no-command", (), needles=("command",)),
        Case("fw-unknown-command", ("frobnicate",), needles=("frobnicate",)),
        Case("fw-generate-extra", ("generate", "--out", "x"), needles=("--out",)),
        Case("fw-check-extra", ("check", "x"), needles=("x",)),
        Case("fw-busload-wheels-zero", (*busload, "--wheels", "0"), needles=("--wheels",)),
        Case("fw-busload-wheels-nine", (*busload, "--wheels", "9"), needles=("--wheels",)),
        Case("fw-busload-wheels-string", (*busload, "--wheels", "four"), needles=("--wheels",)),
        Case("fw-busload-wheels-negative", (*busload, "--wheels", "-3"), needles=("--wheels",)),
        Case("fw-busload-wheels-float", (*busload, "--wheels", "3.5"), needles=("--wheels",)),
        Case("fw-busload-rate-zero", (*busload, "--rate", "0"), needles=("--rate",)),
        Case("fw-busload-rate-nan", (*busload, "--rate", "nan"), needles=("--rate",)),
        Case("fw-busload-rate-string", (*busload, "--rate", "fast"), needles=("--rate",)),
        Case("fw-busload-rate-huge", (*busload, "--rate", "1e300"), needles=("--rate",)),
        Case("fw-busload-bitrate-zero", (*busload, "--bitrate", "0"), needles=("--bitrate",)),
        Case("fw-busload-bitrate-inf", (*busload, "--bitrate", "inf"), needles=("--bitrate",)),
        Case("fw-busload-bitrate-tiny", (*busload, "--bitrate", "1e-300"), needles=("--bitrate",)),
        Case("fw-busload-bitrate-classic-5M", (*busload, "--bitrate", "5000000"),
             needles=("--bitrate",)),
        Case("fw-busload-rate-negative", (*busload, "--rate", "-1000"), needles=("--rate",)),
        Case("fw-busload-baud-zero", (*busload, "--baud", "0"), needles=("--baud",)),
        Case("fw-busload-baud-negative", (*busload, "--baud", "-1"), needles=("--baud",)),
        Case("fw-busload-baud-string", (*busload, "--baud", "abc"), needles=("--baud",)),
        Case("fw-busload-feedback-negative", (*busload, "--feedback-rate", "-1"),
             needles=("--feedback-rate",)),
        Case("fw-busload-feedback-huge", (*busload, "--feedback-rate", "1e300"),
             needles=("--feedback-rate",)),
        Case("fw-busload-unknown", (*busload, "--protocol", "odrive"), needles=("--protocol",)),
        Case("fw-busload-missing-value", (*busload, "--rate"), needles=("--rate",)),
    ]
    emu = ("emulate", "--wheels", "3")
    cases += [
        Case("fw-emulate-no-wheels", ("emulate", "--can", "vcan0"), needles=("--wheels",)),
        Case("fw-emulate-no-link", emu, needles=("--can", "--serial")),
        Case("fw-emulate-both-links", (*emu, "--can", "vcan0", "--serial", "/dev/null"),
             needles=("--serial",)),
        Case("fw-emulate-can-empty", (*emu, "--can", ""), needles=("--can",)),
        Case("fw-emulate-can-path", (*emu, "--can", "/dev/can0"), needles=("--can",)),
        Case("fw-emulate-can-missing", (*emu, "--can", "nosuchcan0"), needles=("nosuchcan0",)),
        Case("fw-emulate-serial-empty", (*emu, "--serial", ""), needles=("--serial",)),
        Case("fw-emulate-serial-missing", (*emu, "--serial", "{d}/ttyNONE"), needles=("{d}/ttyNONE",)),
        Case("fw-emulate-serial-regular-file", (*emu, "--serial", "{d}/m.toml"),
             {"m.toml": mission()}, needles=("{d}/m.toml", "--serial")),
        Case("fw-emulate-serial-directory", (*emu, "--serial", "{d}"), needles=("{d}", "--serial")),
        Case("fw-emulate-wheels-zero", ("emulate", "--wheels", "0", "--can", "vcan0"),
             needles=("--wheels",)),
        Case("fw-emulate-wheels-nine", ("emulate", "--wheels", "9", "--can", "vcan0"),
             needles=("--wheels",)),
        Case("fw-emulate-baud-zero", (*emu, "--serial", "/dev/null", "--baud", "0"),
             needles=("--baud",)),
        Case("fw-emulate-baud-odd", (*emu, "--serial", "/dev/null", "--baud", "12345"),
             needles=("--baud",)),
        Case("fw-emulate-baud-string", (*emu, "--serial", "/dev/null", "--baud", "fast"),
             needles=("--baud",)),
        Case("fw-emulate-rate-zero", (*emu, "--serial", "/dev/null", "--rate", "0"),
             needles=("--rate",)),
        Case("fw-emulate-rate-huge", (*emu, "--serial", "/dev/null", "--rate", "1e300"),
             needles=("--rate",)),
        Case("fw-emulate-scale-tiny", (*emu, "--serial", "/dev/null", "--scale", "1e-300"),
             needles=("--scale",)),
        Case("fw-emulate-scale-huge", (*emu, "--serial", "/dev/null", "--scale", "1e308"),
             needles=("--scale",)),
        Case("fw-emulate-accel-step-zero", (*emu, "--serial", "/dev/null", "--accel-step", "0"),
             needles=("--accel-step",)),
        Case("fw-emulate-accel-step-float", (*emu, "--serial", "/dev/null", "--accel-step", "1.5"),
             needles=("--accel-step",)),
        Case("fw-emulate-base-id-huge", (*emu, "--serial", "/dev/null", "--base-id", "0x800"),
             needles=("--base-id",)),
        Case("fw-emulate-base-id-string", (*emu, "--serial", "/dev/null", "--base-id", "abc"),
             needles=("--base-id",)),
        Case("fw-emulate-mode-unknown", (*emu, "--serial", "/dev/null", "--mode", "fast"),
             needles=("--mode",)),
        Case("fw-emulate-duration-negative", (*emu, "--serial", "/dev/null", "--duration", "-1"),
             needles=("--duration",)),
        Case("fw-emulate-duration-nan", (*emu, "--serial", "/dev/null", "--duration", "nan"),
             needles=("--duration",)),
        Case("fw-emulate-log-directory", (*emu, "--serial", "/dev/null", "--log", "{d}"),
             needles=("--log",)),
        Case("fw-emulate-log-missing-dir", (*emu, "--serial", "/dev/null", "--log",
                                            "{d}/no/x.csv"), needles=("--log",)),
        Case("fw-emulate-log-device", (*emu, "--serial", "/dev/null", "--log", "/dev/full"),
             needles=("--log",)),
        Case("fw-emulate-pty-empty", (*emu, "--pty", ""), needles=("--pty",)),
        Case("fw-emulate-pty-exists", (*emu, "--pty", "{d}/m.toml"), {"m.toml": mission()},
             needles=("--pty {d}/m.toml", "already exists")),
        Case("fw-emulate-pty-directory", (*emu, "--pty", "{d}"), needles=("--pty {d}",)),
        Case("fw-emulate-pty-missing-dir", (*emu, "--pty", "{d}/no/fw"),
             needles=("--pty {d}/no/fw", "writable directory")),
        Case("fw-emulate-pty-is-log", (*emu, "--pty", "{d}/fw", "--log", "{d}/fw"),
             needles=("--log {d}/fw", "the link itself")),
        Case("fw-emulate-pty-and-serial", (*emu, "--pty", "{d}/fw", "--serial", "/dev/null"),
             needles=("--serial",)),
    ]
    for c in cases:
        object.__setattr__(c, "prog", "firmware_protocol")
    return cases


def all_cases() -> list[Case]:
    cases = mission_cases() + file_cases() + table_cases() + cli_cases() + stream_cases() \
        + firmware_cases()
    ids = [c.id for c in cases]
    assert len(ids) == len(set(ids)), sorted({i for i in ids if ids.count(i) > 1})
    return cases
