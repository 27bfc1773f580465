"""The case study's segments and the evaluator on Cortex-M0 and M4 (arm-none-eabi-gcc -Os, own
startup, no C library): at most 4 KB of flash on the M0, no float or 64-bit division helper linked
in, and -- under QEMU (micro:bit = Cortex-M0, MPS2 AN386 = Cortex-M4) -- every evaluated value the
same as the Python evaluator's (their CRC-32 over all ticks).  Skipped without the toolchain."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import EXAMPLES, REPO

sys.path.insert(0, str(REPO / "tools"))
import segments_mcu as mcu  # noqa: E402

pytestmark = pytest.mark.skipif(shutil.which("arm-none-eabi-gcc") is None,
                                reason="arm-none-eabi-gcc not installed (apt-get install gcc-arm-none-eabi)")
needs_qemu = pytest.mark.skipif(shutil.which("qemu-system-arm") is None,
                                reason="qemu-system-arm not installed (apt-get install qemu-system-arm)")
FLASH_LIMIT_M0 = 4096


@pytest.fixture(scope="module")
def table3() -> mcu.Case:
    return mcu.case(EXAMPLES / "table3.toml")


def firmware(tmp_path: Path, case: mcu.Case, cpu: str, **kwargs: bool) -> Path:
    (tmp_path / "omni_segments_table.h").write_text(case.header)
    try:
        return mcu.build(tmp_path, cpu, tmp_path / f"{cpu}.elf", **kwargs)
    except subprocess.CalledProcessError as err:
        pytest.fail(f"{cpu} build failed: {err.stderr}")


def test_table3_and_the_evaluator_fit_4_kb_of_cortex_m0_flash_without_float_or_64_bit_division(
        tmp_path: Path, table3: mcu.Case) -> None:
    measured = mcu.sizes(firmware(tmp_path, table3, "cortex-m0"))
    assert measured["flash"] <= FLASH_LIMIT_M0, measured
    assert measured["symbols"]["omni_segments"] == table3.body_bytes  # the pieces are in it, once
    assert 2 * table3.rows * table3.wheels > 40 * table3.body_bytes
    for feature in ("fw_start", "fw_next", "fw_check", "fw_player_tick"):
        assert measured["symbols"].get(feature, 0) > 0, feature  # the evaluator is linked, not dropped
    assert measured["forbidden"] == []


def test_the_helper_check_sees_a_64_bit_division_and_a_float(tmp_path: Path) -> None:
    (tmp_path / "bad.c").write_text(
        "#include <stdint.h>\nvolatile uint64_t a = 7u, b = 3u; volatile float f = 1.5f;\n"
        "void omni_reset(void);\nvoid omni_reset(void) { a = a / b; f = f * (float)b; for (;;) {} }\n")
    elf = tmp_path / "bad.elf"
    subprocess.run(["arm-none-eabi-gcc", *mcu.CPUS["cortex-m0"], "-Os", "-nostdlib", "-T",
                    str(mcu.LINKER_SCRIPT), str(tmp_path / "bad.c"), "-lgcc", "-o", str(elf)],
                   check=True, capture_output=True)
    found = mcu.sizes(elf)["forbidden"]
    assert "__aeabi_uldivmod" in found and any(name.startswith("__aeabi_f") for name in found)


def test_the_cortex_m4_build(tmp_path: Path, table3: mcu.Case) -> None:
    measured = mcu.sizes(firmware(tmp_path, table3, "cortex-m4"))
    assert measured["forbidden"] == [] and measured["flash"] <= FLASH_LIMIT_M0


@needs_qemu
@pytest.mark.parametrize("cpu", ["cortex-m0", "cortex-m4"])
def test_the_evaluator_gives_the_python_values_on_the_cpu(tmp_path: Path, table3: mcu.Case,
                                                          cpu: str) -> None:
    status, text = mcu.run_qemu(firmware(tmp_path, table3, cpu, semihosting=True), cpu)
    # the firmware checks its CRC, evaluates all 10705 x 3 values and plays them to the end
    assert (status, text.strip()) == (0, f"ok output=0x{table3.output_crc32:08x} ticks=0x{table3.rows:08x}")


@needs_qemu
def test_the_firmware_reports_a_corrupted_piece(tmp_path: Path, table3: mcu.Case) -> None:
    lines = table3.header.splitlines()
    at = next(i for i, line in enumerate(lines) if "w1 ticks 0.." in line)
    first = lines[at].split()[1]  # the second word of wheel 1's first piece: its C0
    lines[at] = lines[at].replace(first, f"0x{int(first[2:-2], 16) ^ 0x4000:08x}u,", 1)
    bad = mcu.Case(**{**table3.__dict__, "header": "\n".join(lines) + "\n"})
    status, text = mcu.run_qemu(firmware(tmp_path, bad, "cortex-m0", semihosting=True), "cortex-m0")
    assert status != 0 and text.startswith("bad ")
