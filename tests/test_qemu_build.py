"""The lm3s6965evb firmware's build (cached per configuration, within the part, its size as
FIRMWARE.md gives it), and ``emulate --target lm3s6965evb``'s refusals: no QEMU or toolchain (exit
2 naming the apt packages), bad options (exit 2), all before QEMU starts."""

from __future__ import annotations

import dataclasses
import os
import re
import shutil
import subprocess
import sys

import pytest

from firmware_protocol import qemu_build
from firmware_protocol.emulator import EmulatorConfig
from tests.helpers import REPO, cli_env

PACKAGES = "apt-get install qemu-system-arm gcc-arm-none-eabi libnewlib-arm-none-eabi"
DOC = REPO / "firmware_protocol" / "FIRMWARE.md"
# the configuration FIRMWARE.md gives the size of
DOC_CONFIG = EmulatorConfig(link="pty", path="fw", wheels=3, rate_hz=1000.0, accel_step_lsb=40,
                            mode="buffered")


def emulate(*args: str, path: str | None = None) -> subprocess.CompletedProcess:
    env = cli_env({"PATH": path} if path is not None else None)
    return subprocess.run([sys.executable, "-m", "firmware_protocol", "emulate", "--target",
                           "lm3s6965evb", *args], env=env, capture_output=True, text=True,
                          timeout=300)


@pytest.mark.qemu
def test_built_once_per_configuration_within_the_part_and_sized_as_documented(tmp_path,
                                                                              monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    elf = qemu_build.build(DOC_CONFIG)
    assert elf.is_relative_to(tmp_path / "omnistream" / "emulator" / "lm3s6965evb")
    built_ns = elf.stat().st_mtime_ns
    assert qemu_build.build(DOC_CONFIG) == elf and elf.stat().st_mtime_ns == built_ns  # cached
    other = qemu_build.build(dataclasses.replace(DOC_CONFIG, wheels=4))
    assert other != elf and other.parent.parent == elf.parent.parent
    size = qemu_build.size(elf)
    print(f"lm3s6965evb firmware (3 wheels, 1 kHz, buffered): text {size.text}, data "
          f"{size.data}, bss {size.bss}: flash {size.flash} B, RAM {size.ram} B")
    assert size.flash <= 256 * 1024 and size.ram <= 62 * 1024  # the part, 2 KB of stack kept
    documented = re.search(r"flash\s+(\d[\d,]*) bytes and\s+(\d[\d,]*) bytes of RAM",
                           DOC.read_text())
    assert documented, "FIRMWARE.md gives no flash/RAM figure"
    flash, ram = (int(v.replace(",", "")) for v in documented.groups())
    assert abs(flash - size.flash) <= 0.1 * size.flash and abs(ram - size.ram) <= 0.1 * size.ram


@pytest.mark.qemu
def test_the_documented_build_command_is_the_one_used():
    text = DOC.read_text()
    for flag in (*qemu_build.CFLAGS, *qemu_build.LDFLAGS, qemu_build.LINKER_SCRIPT,
                 *qemu_build.SOURCES):
        assert flag in text, f"FIRMWARE.md's build command lacks {flag}"


def test_no_qemu_or_no_compiler_is_exit_2_naming_the_packages(tmp_path):
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    link = tmp_path / "fw"
    args = ("--pty", str(link), "--wheels", "3", "--rate", "100")
    proc = emulate(*args, path=str(bin_dir))
    assert proc.returncode == 2 and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "qemu-system-arm not found" in proc.stderr and PACKAGES in proc.stderr
    assert not os.path.lexists(link)
    qemu = shutil.which("qemu-system-arm")
    if qemu is None:
        pytest.skip("qemu-system-arm not installed: the compiler case needs it")
    (bin_dir / "qemu-system-arm").symlink_to(qemu)
    proc = emulate(*args, path=str(bin_dir))
    assert proc.returncode == 2, proc.stderr
    assert "arm-none-eabi-gcc not found" in proc.stderr and PACKAGES in proc.stderr
    assert not os.path.lexists(link)


@pytest.mark.parametrize("args, words", [
    (("--can", "vcan0"), "has no CAN controller"),
    (("--pty", "{tmp}/fw", "--rate", "333"), "--rate 333: SysTick"),
    (("--pty", "{tmp}/fw", "--rate", "20000"), "above 10 kHz"),
    (("--pty", "{tmp}/file"), "exists and is not a symbolic link"),
    (("--pty", "{tmp}/link"), "which is not a pty"),
    (("--pty", "{tmp}/fw", "--log", "{tmp}"), "is a directory"),
    (("--pty", "{tmp}/fw", "--baud", "1234"), "--baud 1234"),
    (("--serial", "{tmp}/file"), "not a serial device"),
])
def test_bad_options_are_exit_2_before_anything_starts(tmp_path, args, words):
    (tmp_path / "file").write_text("keep me")
    (tmp_path / "link").symlink_to(tmp_path / "file")
    args = tuple(a.format(tmp=tmp_path) for a in args)
    proc = emulate(*args, "--wheels", "3")
    assert proc.returncode == 2, proc.stderr
    assert words in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert (tmp_path / "file").read_text() == "keep me" and not (tmp_path / "fw").exists()
    assert os.readlink(tmp_path / "link") == str(tmp_path / "file")


def test_firmware_sources_ship_in_the_package(tmp_path):
    """setuptools' build_py (what a wheel holds) on a copy of the source tree."""
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(REPO / name, src / name)
    for package in ("streamer", "firmware_protocol"):
        shutil.copytree(REPO / package, src / package,
                        ignore=shutil.ignore_patterns("__pycache__"))
    proc = subprocess.run([sys.executable, "-c", "import setuptools; setuptools.setup()", "-q",
                           "build_py", "-d", str(tmp_path / "out")], cwd=src,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    built = tmp_path / "out" / "firmware_protocol"
    here = REPO / "firmware_protocol"
    for sub in ("firmware/lm3s6965evb", "c"):
        wanted = {p.name for p in (here / sub).iterdir() if p.suffix in (".c", ".h", ".ld")}
        assert wanted and {p.name for p in (built / sub).iterdir()} >= wanted, sub
