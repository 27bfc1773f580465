"""omni_receiver.h (with omni_protocol.h and omni_player.h) builds warning-free as C99 with the
strict flags of the header tests, as C++17, for 32-bit x86, and for a Cortex-M4; on the M4 the
object of a minimal firmware (tests/c/omni_rx_firmware.c) has the receiver's ring in its RAM and
nothing in initialised data.  The implementation is compiled only where OMNI_RECEIVER_IMPLEMENTATION
is defined (one file of a program; two is a link error, none leaves the functions undefined), and a
compiler the header has no barrier for must define OMNI_RX_BARRIER.  A compiler that is not
installed skips its test with the reason (fails under OMNISTREAM_REQUIRE_VCAN=1: CI installs them
all, tests/tools_support.py)."""

from __future__ import annotations

import functools
import re
import subprocess
from pathlib import Path

import pytest

from firmware_protocol import BUFFER_ROWS
from firmware_protocol.gen_doc import RING_SLOT_BYTES, SEG_SLOT_BYTES, SEG_WHEEL_BYTES
from tests.tools_support import ARM_GCC_FIX, GXX_FIX, require_m32, require_tool

REPO = Path(__file__).resolve().parent.parent
INCLUDE = f"-I{REPO / 'firmware_protocol' / 'c'}"
FIRMWARE = REPO / "tests" / "c" / "omni_rx_firmware.c"
PLAYER = REPO / "tests" / "c" / "omni_player_firmware.c"
DRIVER = REPO / "tests" / "c" / "omni_rx_driver.c"
IMPL = REPO / "tests" / "c" / "omni_rx_impl.c"
USER = REPO / "tests" / "c" / "omni_rx_user.c"
STRICT = ["-Wall", "-Wextra", "-Werror", "-pedantic", "-Wshadow", "-Wconversion", "-Wsign-conversion"]
ARM = ["arm-none-eabi-gcc", "-std=c99", *STRICT, "-mcpu=cortex-m4", "-mthumb", "-Os"]


def compile_ok(command: list[str]) -> None:
    proc = subprocess.run(command, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


FIXES = {"gcc": "apt install gcc", "g++": GXX_FIX, "arm-none-eabi-gcc": ARM_GCC_FIX}


def needs(name: str):
    """The test needs compiler ``name``: it skips naming the fix without it (fails where required)."""
    def mark(fn):
        @functools.wraps(fn)
        def test(*args, **kwargs):
            require_tool(name, FIXES[name])
            return fn(*args, **kwargs)
        return test
    return mark


@needs("gcc")
@pytest.mark.parametrize("rows, segments", [(BUFFER_ROWS, ()), (2, ()), (32768, ()),
                                            (BUFFER_ROWS, ("-DOMNI_RX_SEGMENTS=16u",)),
                                            (2, ("-DOMNI_RX_SEGMENTS=2u", "-DOMNI_RX_SEG_WHEELS=1"))])
def test_c99_strict(tmp_path, rows, segments):
    compile_ok(["gcc", "-std=c99", *STRICT, "-O2", INCLUDE, f"-DOMNI_BUFFER_ROWS={rows}u", *segments, "-c",
                str(FIRMWARE), "-o", str(tmp_path / "fw.o")])


@needs("gcc")
@pytest.mark.parametrize("value", ["3u", "32u", "1u"])
def test_a_segment_ring_that_is_not_a_power_of_two_up_to_16_is_refused(tmp_path, value):
    proc = subprocess.run(["gcc", "-std=c99", INCLUDE, f"-DOMNI_RX_SEGMENTS={value}", "-c", str(FIRMWARE), "-o",
                           str(tmp_path / "fw.o")], capture_output=True, text=True)
    assert proc.returncode != 0 and "OMNI_RX_SEGMENTS must be 0 or a power of two" in proc.stderr


@needs("gcc")
def test_a_ring_that_is_not_a_power_of_two_is_refused(tmp_path):
    proc = subprocess.run(["gcc", "-std=c99", INCLUDE, "-DOMNI_BUFFER_ROWS=100u", "-c", str(FIRMWARE), "-o",
                           str(tmp_path / "fw.o")], capture_output=True, text=True)
    assert proc.returncode != 0 and "OMNI_BUFFER_ROWS must be a power of two" in proc.stderr


@needs("g++")
def test_cpp17(tmp_path):
    compile_ok(["g++", "-std=c++17", "-Wall", "-Wextra", "-Werror", "-x", "c++", INCLUDE, "-c", str(FIRMWARE),
                "-o", str(tmp_path / "fw.o")])
    compile_ok(["g++", "-std=c++17", "-Wall", "-Wextra", "-Werror", "-x", "c++", INCLUDE, str(DRIVER),
                "-o", str(tmp_path / "driver")])
    compile_ok(["g++", "-std=c++17", "-Wall", "-Wextra", "-Werror", "-x", "c++", INCLUDE, "-DOMNI_RX_SEGMENTS=16u",
                str(DRIVER), "-o", str(tmp_path / "driver_segments")])


@needs("gcc")
def test_one_definition_in_a_program_of_several_files(tmp_path):
    objs = {}
    for name, src, extra in (("impl", IMPL, []), ("user", USER, []),
                             ("user_impl", USER, ["-DOMNI_RECEIVER_IMPLEMENTATION"])):
        objs[name] = tmp_path / f"{name}.o"
        compile_ok(["gcc", "-std=c99", *STRICT, INCLUDE, *extra, "-c", str(src), "-o", str(objs[name])])
    exe = tmp_path / "prog"
    compile_ok(["gcc", str(objs["impl"]), str(objs["user"]), "-o", str(exe)])
    assert subprocess.run([str(exe)], capture_output=True, text=True, check=True).stdout == "ARMED 40\n"
    twice = subprocess.run(["gcc", str(objs["impl"]), str(objs["user_impl"]), "-o", str(exe)],
                           capture_output=True, text=True)
    assert twice.returncode != 0 and "multiple definition of `omni_rx_init'" in twice.stderr
    none = subprocess.run(["gcc", str(objs["user"]), "-o", str(exe)], capture_output=True, text=True)
    assert none.returncode != 0 and "undefined reference to `omni_rx_init'" in none.stderr
    nm = subprocess.run(["nm", str(objs["user"])], capture_output=True, text=True, check=True).stdout
    assert not re.findall(r" [Tt] omni_rx_", nm), nm  # a user file compiles no receiver code of its own


@needs("gcc")
def test_a_compiler_without_a_barrier_must_define_one(tmp_path):
    # the header's default barrier is GCC/Clang inline asm: without __GNUC__ there is none
    probe = tmp_path / "probe.c"
    probe.write_text("#undef __GNUC__\n#include \"omni_receiver.h\"\n")
    proc = subprocess.run(["gcc", "-std=c99", INCLUDE, "-fsyntax-only", str(probe)], capture_output=True, text=True)
    assert proc.returncode != 0 and "define OMNI_RX_BARRIER() for this compiler" in proc.stderr
    probe.write_text("#undef __GNUC__\n#define OMNI_RX_BARRIER() do { } while (0)\n"
                     "#include \"omni_receiver.h\"\n")
    proc = subprocess.run(["gcc", "-std=c99", INCLUDE, "-fsyntax-only", str(probe)], capture_output=True, text=True)
    assert "OMNI_RX_BARRIER" not in proc.stderr


def test_m32(tmp_path):
    require_m32()
    compile_ok(["gcc", "-m32", "-std=c99", *STRICT, INCLUDE, str(DRIVER), "-o", str(tmp_path / "driver32")])
    compile_ok(["gcc", "-m32", "-std=c99", *STRICT, INCLUDE, "-DOMNI_RX_SEGMENTS=16u", str(DRIVER), "-o",
                str(tmp_path / "driver32s")])


def arm_size(obj: Path) -> dict[str, int]:
    proc = subprocess.run(["arm-none-eabi-size", str(obj)], capture_output=True, text=True, check=True)
    text, data, bss = map(int, proc.stdout.splitlines()[1].split()[:3])
    return {"text": text, "data": data, "bss": bss}


@needs("arm-none-eabi-gcc")
def test_cortex_m4_object_and_its_size(tmp_path):
    sizes = {}
    for rows in (BUFFER_ROWS, 64):
        obj = tmp_path / f"rx{rows}.o"
        compile_ok([*ARM, INCLUDE, f"-DOMNI_BUFFER_ROWS={rows}u", "-c", str(FIRMWARE), "-o", str(obj)])
        sizes[rows] = arm_size(obj)
        nm = subprocess.run(["arm-none-eabi-nm", "-S", str(obj)], capture_output=True, text=True, check=True)
        undefined = re.findall(r"^\s+U (\S+)$", nm.stdout, re.M)
        assert not [u for u in undefined if "malloc" in u or u.startswith(("__aeabi_d", "__aeabi_f", "__aeabi_l"))], undefined
    assert sizes[BUFFER_ROWS]["data"] == 0
    # the ring is the bulk of the RAM: more rows, more bss, by at least a setpoint row per ring row
    assert sizes[BUFFER_ROWS]["bss"] - sizes[64]["bss"] >= (BUFFER_ROWS - 64) * 2 * 8
    assert (sizes[BUFFER_ROWS]["bss"] - sizes[64]["bss"]) / (BUFFER_ROWS - 64) == RING_SLOT_BYTES  # the doc's figure
    assert sizes[BUFFER_ROWS]["text"] == pytest.approx(sizes[64]["text"], rel=0.2)
    player = tmp_path / "player.o"
    compile_ok([*ARM, INCLUDE, "-c", str(PLAYER), "-o", str(player)])
    assert 0 < arm_size(player)["text"] < sizes[BUFFER_ROWS]["text"]


def firmware_table() -> dict[str, tuple[int, int, int]]:
    """FIRMWARE.md's table of the receiver's sizes: build -> (M0 text, M4 text, bss)."""
    text = (REPO / "firmware_protocol" / "FIRMWARE.md").read_text()
    rows = re.findall(r"^\| ([^|]+) \| (\d+) B \| (\d+) B \| (\d+) B \|$", text, re.M)
    return {name.strip(): (int(m0), int(m4), int(bss)) for name, m0, m4, bss in rows}


SEGMENT_BUILDS = {  # FIRMWARE.md's rows and their options
    "rows only (`OMNI_BUFFER_ROWS` = 256)": (),
    "+ segments, 16 pieces x 3 wheels": ("-DOMNI_RX_SEGMENTS=16u", "-DOMNI_RX_SEG_WHEELS=3"),
    "+ segments, 16 pieces x 4 wheels": ("-DOMNI_RX_SEGMENTS=16u", "-DOMNI_RX_SEG_WHEELS=4"),
    "segments only: 16 pieces x 3 wheels, `OMNI_BUFFER_ROWS` = 2": ("-DOMNI_RX_SEGMENTS=16u", "-DOMNI_RX_SEG_WHEELS=3",
                                                                     "-DOMNI_BUFFER_ROWS=2u"),
}


@needs("arm-none-eabi-gcc")
def test_segments_flash_and_ram_on_cortex_m0_and_m4_as_documented(tmp_path):
    documented = firmware_table()
    measured = {}
    for name, options in {**SEGMENT_BUILDS, "8 pieces": ("-DOMNI_RX_SEGMENTS=8u", "-DOMNI_RX_SEG_WHEELS=3")}.items():
        sizes = []
        for cpu in ("cortex-m0", "cortex-m4"):
            obj = tmp_path / f"fw_{len(measured)}_{cpu}.o"
            compile_ok([*ARM[:-3], f"-mcpu={cpu}", "-mthumb", "-Os", "-ffunction-sections", INCLUDE, *options,
                        "-c", str(FIRMWARE), "-o", str(obj)])
            nm = subprocess.run(["arm-none-eabi-nm", "-u", str(obj)], capture_output=True, text=True, check=True)
            assert not re.findall(r"__aeabi_(d|f|l)\w*", nm.stdout), nm.stdout  # no float, no 64-bit helpers
            sizes.append(arm_size(obj))
        measured[name] = (sizes[0]["text"], sizes[1]["text"], sizes[1]["bss"])
    print(measured)
    for name in SEGMENT_BUILDS:
        for got, doc in zip(measured[name], documented[name]):
            assert abs(got - doc) <= 0.1 * doc, (name, measured[name], documented[name])
    three, four = measured["+ segments, 16 pieces x 3 wheels"][2], measured["+ segments, 16 pieces x 4 wheels"][2]
    assert three - measured["8 pieces"][2] == 3 * 8 * SEG_SLOT_BYTES  # the doc's bytes per piece slot
    assert abs(four - three - (16 * SEG_SLOT_BYTES + SEG_WHEEL_BYTES)) <= 8  # and per wheel
