#!/usr/bin/env python3
"""Flash and RAM of exported segments on Cortex-M0 and M4, and the evaluator run under QEMU.

    python3 tools/segments_mcu.py [MISSION.toml ...] [--json FILE]

For each mission (default: the case study, streamer/examples/table3.toml, and the same mission on
an omni4 base): plan it, export it as c-segments, link tests/c/segments_mcu.c (its own vector table
and reset handler, no C library) with ``arm-none-eabi-gcc -mcpu=cortex-m0 -mthumb -Os`` and with
``-mcpu=cortex-m4 -mfloat-abi=hard -mfpu=fpv4-sp-d16``, and print flash (text + data) and RAM (data
+ bss) from ``arm-none-eabi-size``, the code of each feature from ``arm-none-eabi-nm -S`` (one
non-inlined wrapper each), the helper symbols the link pulled in from libgcc (none expected: no
float, no 64-bit division), and, when ``qemu-system-arm`` is installed, what the firmware reports on
an emulated micro:bit (Cortex-M0) and MPS2 AN386 (Cortex-M4): the CRC-32 of every value it
evaluated, compared with the Python evaluator's.
"""

from __future__ import annotations

import argparse
import dataclasses
import re
import shutil
import subprocess
import sys
import tempfile
import zlib
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from streamer.cli.cmd_export import render_segments  # noqa: E402
from streamer.mission import load_mission  # noqa: E402
from streamer.tablebuild import build_table  # noqa: E402

SOURCE = REPO / "tests" / "c" / "segments_mcu.c"
LINKER_SCRIPT = REPO / "tests" / "c" / "segments_mcu.ld"
CPUS = {"cortex-m0": ["-mcpu=cortex-m0", "-mthumb"],
        "cortex-m4": ["-mcpu=cortex-m4", "-mthumb", "-mfloat-abi=hard", "-mfpu=fpv4-sp-d16"]}
QEMU_MACHINES = {"cortex-m0": "microbit", "cortex-m4": "mps2-an386"}
CFLAGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic", "-Wshadow", "-Wconversion",
          "-Wsign-conversion", "-Os", "-ffunction-sections", "-fdata-sections",
          "-fno-tree-loop-distribute-patterns", "-nostdlib", "-Wl,--gc-sections"]
FEATURES = {  # wrapper / helper symbol -> what it is
    "fw_start": "omni_seg_start (checks the body)", "omni_segments_start": "",
    "fw_next": "omni_seg_next + omni_seg_eval (one tick)", "omni_seg_next": "",
    "fw_check": "CRC-32 check of the pieces", "omni_crc32_update": "",
    "fw_output_crc32": "output CRC self-test", "fw_player_start": "player start",
    "fw_player_tick": "player tick (ramp)", "omni_ramp_vec": "", "fw_player_stop": "player stop",
    "main": "this test's main", "omni_reset": "reset handler", "omni_vectors": "vector table",
}
# helpers libgcc links in for what the CPU cannot do itself: __aeabi_ldivmod, __aeabi_uldivmod,
# __aeabi_f*, __aeabi_d* (64-bit division, float, double) and every other __aeabi_*, __divdi3, __addsf3 ...
FORBIDDEN = re.compile(r"^__(aeabi_\w+|\w+(di|si|sf|df)\d)$")


def arm_gcc() -> str | None:
    return shutil.which("arm-none-eabi-gcc")


def build(header_dir: Path, cpu: str, out: Path, *, semihosting: bool = False) -> Path:
    """Link the test firmware against ``header_dir/omni_segments_table.h``; raises
    CalledProcessError with the compiler's message."""
    cmd = [arm_gcc() or "arm-none-eabi-gcc", *CFLAGS, *CPUS[cpu], "-T", str(LINKER_SCRIPT),
           "-I", str(header_dir), *(["-DOMNI_SEMIHOSTING"] if semihosting else []), str(SOURCE),
           "-lgcc", "-o", str(out)]
    subprocess.run(cmd, check=True, capture_output=True, text=True)
    return out


def sizes(elf: Path) -> dict[str, Any]:
    """flash = text + data, ram = data + bss (arm-none-eabi-size), and nm -S sizes by name."""
    text, data, bss = map(int, subprocess.run(["arm-none-eabi-size", str(elf)], check=True,
                                              capture_output=True, text=True).stdout.splitlines()[1]
                          .split()[:3])
    symbols: dict[str, int] = {}
    names = []
    for line in subprocess.run(["arm-none-eabi-nm", "-S", str(elf)], check=True, capture_output=True,
                               text=True).stdout.splitlines():
        parts = line.split()
        names.append(parts[-1])
        if len(parts) == 4:
            symbols[parts[3].split(".")[0]] = symbols.get(parts[3].split(".")[0], 0) + int(parts[1], 16)
    return {"flash": text + data, "ram": data + bss, "text": text, "data": data, "bss": bss,
            "symbols": symbols, "forbidden": sorted(n for n in names if FORBIDDEN.match(n))}


def run_qemu(elf: Path, cpu: str, timeout_s: float = 120.0) -> tuple[int, str]:
    """(QEMU's exit status, what the firmware wrote over semihosting) -- 0 when it reported ok."""
    console = elf.with_suffix(".semihosting.txt")
    console.unlink(missing_ok=True)
    proc = subprocess.run(["qemu-system-arm", "-M", QEMU_MACHINES[cpu], "-display", "none",
                           "-monitor", "none", "-serial", "none",
                           "-chardev", f"file,id=semihosting,path={console}",
                           "-semihosting-config", "enable=on,target=native,chardev=semihosting",
                           "-kernel", str(elf)], stdin=subprocess.DEVNULL, capture_output=True,
                          text=True, timeout=timeout_s)
    return proc.returncode, console.read_text() if console.exists() else proc.stderr


@dataclasses.dataclass
class Case:
    name: str
    rows: int
    wheels: int
    pieces: int
    body_bytes: int
    output_crc32: int
    header: str


def case(mission_path: Path, kind: str | None = None) -> Case:
    """The mission (on a robot of ``kind``: its [robot] kind line replaced) planned and exported."""
    if kind is not None:
        text = re.sub(r'(?m)^kind = "\w+"', f'kind = "{kind}"', mission_path.read_text())
        with tempfile.TemporaryDirectory(prefix="segments-mcu-") as tmp:
            (Path(tmp) / mission_path.name).write_text(text)
            mission = load_mission(Path(tmp) / mission_path.name)
    else:
        mission = load_mission(mission_path)
    table, _report = build_table(mission)
    header, fit = render_segments(table, "c-segments", str(mission_path))
    assert isinstance(header, str)
    crc = zlib.crc32(fit.values().astype("<i2").tobytes()) & 0xFFFFFFFF
    return Case(f"{mission_path.stem} ({mission.robot.kind})", table.rows, table.n_wheels, fit.pieces,
                fit.body_bytes, crc, header)


def measure(c: Case, work: Path) -> dict[str, Any]:
    (work / "omni_segments_table.h").write_text(c.header)
    out: dict[str, Any] = {"case": c.name, "rows": c.rows, "wheels": c.wheels, "pieces": c.pieces,
                           "body_bytes": c.body_bytes, "rows_bytes": 2 * c.rows * c.wheels}
    for cpu in CPUS:
        out[cpu] = sizes(build(work, cpu, work / f"{cpu}.elf"))
        if shutil.which("qemu-system-arm"):
            status, text = run_qemu(build(work, cpu, work / f"{cpu}-sh.elf", semihosting=True), cpu)
            out[cpu]["qemu"] = text.strip()
            out[cpu]["qemu_ok"] = status == 0 and text.startswith(f"ok output=0x{c.output_crc32:08x} ")
    return out


def report(result: dict[str, Any]) -> None:
    print(f"{result['case']}: {result['rows']} rows x {result['wheels']} wheels, {result['pieces']} "
          f"pieces, {result['body_bytes']} bytes of pieces (rows: {result['rows_bytes']} bytes)")
    for cpu in CPUS:
        r = result[cpu]
        sym = r["symbols"]
        parts = [f"{name} {sym.get(name, 0)}" for name in FEATURES if sym.get(name)]
        print(f"  {cpu}: flash {r['flash']} B (pieces {sym.get('omni_segments', 0)}), RAM {r['ram']} B "
              f"(evaluator state {sym.get('evaluator', 0)}, player {sym.get('player', 0)}); "
              f"libgcc helpers: {', '.join(r['forbidden']) or 'none'}")
        print("    code by symbol: " + ", ".join(parts))
        if "qemu" in r:
            print(f"    qemu {QEMU_MACHINES[cpu]}: {r['qemu']} ({'matches' if r['qemu_ok'] else 'DIFFERS FROM'} "
                  f"the Python evaluator)")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("missions", nargs="*", type=Path, help="missions (default: table3 on omni3 and omni4)")
    p.add_argument("--json", metavar="FILE", help="also write the results as JSON")
    args = p.parse_args(argv)
    if arm_gcc() is None:
        print("segments_mcu: arm-none-eabi-gcc not installed (apt-get install gcc-arm-none-eabi)",
              file=sys.stderr)
        return 2
    table3 = REPO / "streamer" / "examples" / "table3.toml"
    cases = [case(m) for m in args.missions] or [case(table3), case(table3, "omni4")]
    results = []
    with tempfile.TemporaryDirectory(prefix="segments-mcu-") as tmp:
        for c in cases:
            results.append(measure(c, Path(tmp)))
            report(results[-1])
    if args.json:
        import bench_common as bc  # noqa: E402  (next to this file)
        bc.write_json(args.json, {**bc.header("segments_mcu"), "results": results})
    return 0


if __name__ == "__main__":
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    sys.exit(main())
