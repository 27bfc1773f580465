"""The lm3s6965evb firmware (``firmware/lm3s6965evb/``) built with ``arm-none-eabi-gcc``, cached.

The receiver's configuration is compiled in (``-DOMNI_FW_*``, as a product firmware has it), so each
configuration is its own build: the ELF is cached under ``$XDG_CACHE_HOME/omnistream/emulator/
lm3s6965evb/<hash>/`` (default ``~/.cache``), the hash covering the firmware sources, every header
of ``c/``, the compiler's path and ``--version`` text, the flags and the configuration.  A missing
compiler, newlib or QEMU is :class:`~firmware_protocol.emulator.EmulatorError` with exit 2, naming
the apt packages.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from .emulator import EmulatorConfig, EmulatorError, cache_dir

TARGET = "lm3s6965evb"
GCC = "arm-none-eabi-gcc"
SIZE = "arm-none-eabi-size"
QEMU = "qemu-system-arm"
APT_PACKAGES = "qemu-system-arm gcc-arm-none-eabi libnewlib-arm-none-eabi"
CPU_HZ = 50_000_000  # BOARD_CPU_HZ of board.h: the PLL at 50 MHz drives SysTick
CFLAGS = ("-mcpu=cortex-m3", "-mthumb", "-std=c99", "-Os", "-Wall", "-Wextra",
          "-ffunction-sections", "-fdata-sections")
LDFLAGS = ("-nostartfiles", "--specs=nano.specs", "-Wl,--gc-sections")
SOURCES = ("main.c", "board.c", "trace.c", "startup.c")
LINKER_SCRIPT = "lm3s6965evb.ld"
ELF = "firmware.elf"


@dataclass(frozen=True)
class Size:
    """``arm-none-eabi-size`` of the ELF: flash is text + data, RAM is data + bss."""

    text: int
    data: int
    bss: int

    @property
    def flash(self) -> int:
        return self.text + self.data

    @property
    def ram(self) -> int:
        return self.data + self.bss


def tool(name: str) -> str:
    """The path of ``name``, or exit 2 naming the packages to install."""
    path = shutil.which(name)
    if path is None:
        raise EmulatorError(f"emulate --target {TARGET}: {name} not found (fix: apt-get install "
                            f"{APT_PACKAGES})")
    return path


def _check_newlib(gcc: str) -> None:
    """The toolchain's C library (newlib: stdint.h, string.h, memcpy) is a separate package."""
    found = subprocess.run([gcc, "-mcpu=cortex-m3", "-mthumb", "--specs=nano.specs",
                            "-print-file-name=libc_nano.a"], capture_output=True, text=True,
                           timeout=60).stdout.strip()
    if not os.path.isabs(found):
        raise EmulatorError(f"emulate --target {TARGET}: {gcc} has no C library (newlib) (fix: "
                            f"apt-get install {APT_PACKAGES})")


def defines(cfg: EmulatorConfig) -> tuple[str, ...]:
    """The receiver's configuration as the ``-D`` options of main.c."""
    modes = {"live": "OMNI_MODE_LIVE", "buffered": "(OMNI_MODE_LIVE|OMNI_MODE_BUFFERED)",
             "segments": "(OMNI_MODE_LIVE|OMNI_MODE_BUFFERED|OMNI_MODE_SEGMENTS)"}[cfg.mode]
    segments = ("-DOMNI_RX_SEGMENTS=16u", f"-DOMNI_RX_SEG_WHEELS={cfg.wheels}u") if cfg.mode == "segments" else ()
    return segments + (f"-DOMNI_FW_WHEELS={cfg.wheels}u", f"-DOMNI_FW_RATE_MHZ={cfg.rate_mhz}uL",
            f"-DOMNI_FW_ACCEL_STEP_LSB={cfg.accel_step_lsb}u",
            f"-DOMNI_FW_SCALE={cfg.scale_radps_per_lsb!r}f", f"-DOMNI_FW_MODES={modes}",
            f"-DOMNI_FW_BASE_ID=0x{cfg.base_id:X}u", f"-DOMNI_FW_BAUD={cfg.baud}uL")


def rate_problem(rate_mhz: int) -> str:
    """Why SysTick cannot tick at ``rate_mhz`` ('' when it can): a whole number of core cycles per
    tick, within its 24-bit counter, at most 10 kHz."""
    cycles, rest = divmod(CPU_HZ * 1000, rate_mhz)
    if rest or not 1000 <= cycles <= 1 << 24:
        return (f"SysTick ticks every whole number of {CPU_HZ // 1_000_000} MHz core cycles, "
                f"1000 .. {1 << 24} of them (3 Hz .. 50 kHz)")
    if rate_mhz > 10_000_000:
        return "above 10 kHz the emulated core spends its time in the tick"
    return ""


def sources() -> dict[str, bytes]:
    """``fw/<name>`` for the firmware's files, ``c/<name>`` for the protocol headers."""
    pkg = resources.files(__package__)
    out: dict[str, bytes] = {}
    for entry in sorted(pkg.joinpath("firmware").joinpath(TARGET).iterdir(), key=lambda e: e.name):
        if entry.name.endswith((".c", ".h", ".ld")):
            out[f"fw/{entry.name}"] = entry.read_bytes()
    for entry in sorted(pkg.joinpath("c").iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".h"):
            out[f"c/{entry.name}"] = entry.read_bytes()
    return out


def build_key(gcc: str, files: dict[str, bytes], options: tuple[str, ...]) -> str:
    try:
        version = subprocess.run([gcc, "--version"], capture_output=True, text=True,
                                 timeout=60).stdout
    except OSError as err:
        raise EmulatorError(f"emulate --target {TARGET}: cannot run {gcc}: {err}") from err
    digest = hashlib.sha256()
    for part in (os.path.realpath(gcc), version, " ".join(CFLAGS + LDFLAGS + options)):
        digest.update(part.encode() + b"\0")
    for name, data in files.items():
        digest.update(name.encode() + b"\0" + hashlib.sha256(data).digest())
    return digest.hexdigest()[:32]


def command(gcc: str, src: Path, inc: Path, options: tuple[str, ...], out: Path) -> list[str]:
    """The one compile-and-link command (FIRMWARE.md shows it)."""
    return [gcc, *CFLAGS, *LDFLAGS, "-T", str(src / LINKER_SCRIPT), "-I", str(inc), *options,
            *(str(src / name) for name in SOURCES), "-o", str(out)]


def build(cfg: EmulatorConfig) -> Path:
    """The firmware ELF for ``cfg``, compiled now or found in the cache."""
    gcc = tool(GCC)
    files = sources()
    options = defines(cfg)
    target = cache_dir() / TARGET / build_key(gcc, files, options) / ELF
    if target.is_file():
        return target
    _check_newlib(gcc)
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        for name, data in files.items():
            (Path(tmp) / name).parent.mkdir(exist_ok=True)
            (Path(tmp) / name).write_bytes(data)
        elf = Path(tmp) / ELF
        proc = subprocess.run(command(gcc, Path(tmp) / "fw", Path(tmp) / "c", options, elf),
                              capture_output=True, text=True, timeout=300)
        if proc.returncode != 0:
            first = (proc.stderr.strip().splitlines() or ["no message"])[0]
            raise EmulatorError(f"emulate --target {TARGET}: {GCC} failed: {first}", code=1)
        os.replace(elf, target)  # atomic: a concurrent build of the same key is harmless
    return target


def size(elf: Path) -> Size:
    """``arm-none-eabi-size`` (Berkeley format) of ``elf``."""
    out = subprocess.run([tool(SIZE), str(elf)], capture_output=True, text=True, check=True,
                         timeout=60).stdout.splitlines()
    text, data, bss = (int(v) for v in out[1].split()[:3])
    return Size(text, data, bss)
