"""Helpers of the QEMU target tests: ``emulate --target lm3s6965evb`` on a pty of its own, with the
lines it ends with (the emulated clock and the summary) and the QEMU process it started."""

from __future__ import annotations

import os
import re
import signal
import time
from dataclasses import dataclass
from pathlib import Path

from tests.emulator_support import EmulatorRun, Reaper, Trace, read_trace

RATE_HZ = 100
ACCEL_STEP_100HZ = 400   # 400 rad/s^2 at 100 Hz and 0.01 rad/s per LSB: the missions' limit
CLOCK_LINE = re.compile(r"emulated clock ([0-9.]+) ticks/s over ([0-9.]+) s of wall time")


@dataclass(frozen=True)
class Ended:
    code: int
    summary: str
    trace: Trace
    clock_hz: float | None   # the firmware's ticks per wall second (the emulator's clock line,
    wall_s: float            # printed after half a second or more)
    stderr: str

    def lost_ticks(self, rate_hz: float = RATE_HZ) -> float:
        """Ticks the emulated clock fell behind the wall clock over the run."""
        assert self.clock_hz is not None, self.stderr
        return (rate_hz - self.clock_hz) * self.wall_s


class QemuRun(EmulatorRun):
    """The firmware under QEMU at 100 Hz, logging every tick; UART0 on a pty of its own (the
    streamer opens ``link``) or, given ``serial`` (the two ends of a socat pair), on its first."""

    def __init__(self, reaper: Reaper, tmp_path: Path, *extra: str, wheels: int = 3,
                 serial: tuple[str, str] | None = None) -> None:
        self.link = Path(serial[1]) if serial else tmp_path / "fw"
        uart0 = ["--serial", serial[0]] if serial else ["--pty", str(self.link)]
        super().__init__(reaper, tmp_path, ["--target", "lm3s6965evb", *uart0], wheels,
                         "--rate", str(RATE_HZ), "--accel-step", str(ACCEL_STEP_100HZ), *extra)
        found = re.search(r"\(pid (\d+)\)", self.banner)
        assert found and (serial or self.link.is_symlink()), self.banner
        self.qemu_pid = int(found.group(1))

    def end(self, sig: int = signal.SIGTERM) -> Ended:
        """Signal the emulator; returns what it ended with."""
        self.proc.send_signal(sig)
        _, err = self.proc.communicate(timeout=120)
        lines = err.strip().splitlines()
        assert lines and lines[-1].startswith("emulator: "), err
        clock = CLOCK_LINE.search(err)
        return Ended(self.proc.returncode, lines[-1], read_trace(self.log, self.wheels),
                     float(clock.group(1)) if clock else None,
                     float(clock.group(2)) if clock else 0.0, err)


def gone(pid: int, timeout_s: float = 60.0) -> bool:
    """Whether ``pid`` ends (or is a zombie nobody reaps) within ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            stat = Path(f"/proc/{pid}/stat").read_text()
        except FileNotFoundError:
            return True
        if stat.rsplit(")", 1)[1].split()[0] == "Z":
            return True
        time.sleep(0.05)
    return False


def kill_if_running(pid: int) -> None:
    try:
        os.kill(pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
