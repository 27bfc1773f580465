"""Helpers and fixtures for tests on real SocketCAN (`vcan0`), observed by can-utils' `candump`.

Use them from a test module marked `pytestmark = pytest.mark.vcan` (tests/conftest.py skips such
tests where vcan0 is not up, and re-exports the fixtures below; tools/test runs them on the host's
vcan0 or in the VM of tools/vcan-vm):

* `vcan_channel`: name of the up vcan interface (vcan0, or $OMNISTREAM_VCAN_CHANNEL).
* `candump`: `start = candump; cap = start()` launches `candump -L -r 64MiB <channel>` and returns
  once its socket is bound, so no frame sent afterwards is missed (output to a file and a large
  receive buffer, so a burst is not dropped); `cap.stop()` returns the frames it saw, in order, as
  `CandumpFrame`s.

Plus context managers that put the interface into the failure states a streamer must survive:
`full_tx_queue(channel)` (every send beyond one queued frame fails with ENOBUFS) and
`interface_down(channel)` (sends fail with ENETDOWN).
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import socket
import subprocess
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

VCAN_CHANNEL = os.environ.get("OMNISTREAM_VCAN_CHANNEL", "vcan0")
RCVLIST_ALL = Path("/proc/net/can/rcvlist_all")
_READY_TIMEOUT_S = 30.0  # generous: the VM runs everything several times slower
# candump's receive buffer.  With its output going to a file, candump kept a 5000-frame burst in the
# VM even at the default buffer; the larger one is insurance for a reader slowed down further
# (the kernel drops what overflows, which would say nothing about the sender).
CANDUMP_RCVBUF_BYTES = 64 * 1024 * 1024
_LINE = re.compile(r"^\((?P<ts>[0-9.]+)\)\s+(?P<chan>\S+)\s+"
                   r"(?P<id>[0-9A-Fa-f]{3}|[0-9A-Fa-f]{8})#(?P<rest>.*)$")


def vcan_available(channel: str = VCAN_CHANNEL) -> bool:
    """True when `channel` exists, is up, and this kernel opens CAN_RAW sockets."""
    flags = Path(f"/sys/class/net/{channel}/flags")
    try:
        if not int(flags.read_text(), 16) & 0x1:  # IFF_UP
            return False
        with socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW) as sock:
            sock.bind((channel,))
    except (OSError, ValueError, AttributeError):
        return False
    return True


@dataclass(frozen=True)
class CandumpFrame:
    """One line of `candump -L` output (classic CAN frames only)."""

    timestamp_s: float
    channel: str
    arbitration_id: int
    is_extended_id: bool
    is_remote_frame: bool
    data: bytes


def parse_candump_line(line: str) -> CandumpFrame:
    """Parse `(1700000000.123456) vcan0 123#DEADBEEF`; raises ValueError on anything else."""
    match = _LINE.match(line.strip())
    if match is None or match["rest"].startswith("#"):
        raise ValueError(f"not a classic-CAN candump -L line: {line!r}")
    ident, rest = match["id"], match["rest"]
    remote = rest.startswith("R")
    return CandumpFrame(float(match["ts"]), match["chan"], int(ident, 16), len(ident) == 8, remote,
                        b"" if remote else bytes.fromhex(rest))


def _tx_packets(channel: str) -> int:
    """Frames `channel` has transmitted: every one of them reaches candump (CAN_RAW loopback)."""
    return int(Path(f"/sys/class/net/{channel}/statistics/tx_packets").read_text())


def _raw_receivers(channel: str) -> int:
    """Unfiltered CAN_RAW sockets bound to `channel`, per the kernel's receive list."""
    lines = RCVLIST_ALL.read_text().splitlines()
    return sum(1 for line in lines if line.split()[:1] == [channel] and line.endswith("raw"))


class CandumpCapture:
    """A running `candump -L CHANNEL`; `stop()` ends it and returns the parsed frames."""

    def __init__(self, channel: str) -> None:
        if shutil.which("candump") is None:
            pytest.fail("candump not found: apt-get install can-utils (tools/vcan-vm --install)")
        before = _raw_receivers(channel)
        self.channel = channel
        argv = ["candump", "-L", "-r", str(CANDUMP_RCVBUF_BYTES), channel]
        # Output to a file, not a pipe: a pipe nobody reads fills after ~1000 lines, candump then
        # blocks writing and the kernel drops what arrives meanwhile.
        self._out = tempfile.TemporaryFile(mode="w+", prefix="candump-")
        self._proc = subprocess.Popen(argv, stdout=self._out, stderr=subprocess.PIPE, text=True)
        self._wait_bound(before)
        self._tx_before = _tx_packets(channel)

    def _wait_bound(self, before: int) -> None:
        deadline = time.monotonic() + _READY_TIMEOUT_S
        while _raw_receivers(self.channel) <= before:
            if self._proc.poll() is not None or time.monotonic() > deadline:
                self._proc.kill()
                _, err = self._proc.communicate()
                pytest.fail(f"candump -L {self.channel} did not start: {err.strip()}")
            time.sleep(0.01)

    def _printed(self) -> int:
        return os.pread(self._out.fileno(), os.fstat(self._out.fileno()).st_size, 0).count(b"\n")

    def stop(self) -> list[CandumpFrame]:
        """SIGINT candump (it exits 0) once it has printed as many frames as the interface sent
        since it bound (or after a hang guard), return every frame it printed, in order.

        candump prints and flushes each frame it reads, and drops what is still queued on its
        socket when SIGINT arrives: without the wait a slow reader would lose the last frames.
        """
        deadline = time.monotonic() + _READY_TIMEOUT_S
        while (self._proc.poll() is None and time.monotonic() < deadline
               and self._printed() < _tx_packets(self.channel) - self._tx_before):
            time.sleep(0.01)
        if self._proc.poll() is None:
            self._proc.send_signal(signal.SIGINT)
        _, err = self._proc.communicate(timeout=_READY_TIMEOUT_S)
        assert self._proc.returncode == 0, (self._proc.returncode, err)
        self._out.seek(0)
        lines = self._out.read().splitlines()
        self._out.close()
        return [parse_candump_line(line) for line in lines if line.strip()]

    def kill(self) -> None:
        """End candump without collecting (teardown of a test that failed early)."""
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.communicate()
        self._out.close()


@pytest.fixture
def vcan_channel() -> str:
    """Name of the up vcan interface; fails (never skips) when it is missing."""
    if not vcan_available(VCAN_CHANNEL):
        pytest.fail(f"{VCAN_CHANNEL} is not up here: sudo tools/setup-vcan {VCAN_CHANNEL}")
    return VCAN_CHANNEL


@pytest.fixture
def candump(vcan_channel: str) -> Iterator[Callable[..., CandumpCapture]]:
    """Factory: `candump()` (or `candump("vcan1")`) starts a capture that is bound on return."""
    started: list[CandumpCapture] = []

    def start(channel: str = vcan_channel) -> CandumpCapture:
        capture = CandumpCapture(channel)
        started.append(capture)
        return capture

    yield start
    for capture in started:
        capture.kill()


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


@contextlib.contextmanager
def full_tx_queue(channel: str) -> Iterator[None]:
    """A transmit queue of one frame that drains every 10 s: sends beyond it fail with ENOBUFS.

    vcan has no queue of its own (its qdisc is `noqueue`, so `txqueuelen 1` changes nothing: tested
    in test_vcan_raw.py); a netem qdisc with `limit 1` stands in for a CAN controller whose
    transmit mailbox is full.  Needs root (the VM runs as root).
    """
    subprocess.run(["tc", "qdisc", "replace", "dev", channel, "root", "netem", "delay", "10s",
                    "limit", "1"], check=True, capture_output=True, text=True)
    try:
        yield
    finally:
        subprocess.run(["tc", "qdisc", "del", "dev", channel, "root"], capture_output=True)


@contextlib.contextmanager
def interface_down(channel: str) -> Iterator[None]:
    """`ip link set CHANNEL down` for the block (sends fail with ENETDOWN), up again after."""
    _ip("link", "set", channel, "down")
    try:
        yield
    finally:
        _ip("link", "set", channel, "up")
