"""tools/setup-vcan on a kernel with CAN (the VM's, or a Linux host's): creates, raises, is
idempotent, refuses what it must not touch, and says how to fix what it cannot do."""

from __future__ import annotations

import os
import subprocess
import uuid
from collections.abc import Iterator
from pathlib import Path

import can
import pytest

from tests.helpers import REPO

pytestmark = [pytest.mark.vcan,
              pytest.mark.skipif(os.geteuid() != 0, reason="creates interfaces: needs root")]

SETUP_VCAN = REPO / "tools" / "setup-vcan"
NOBODY = ["setpriv", "--reuid=65534", "--regid=65534", "--clear-groups"]


def _setup(*args: str, prefix: tuple[str, ...] = ()) -> subprocess.CompletedProcess:
    return subprocess.run([*prefix, str(SETUP_VCAN), *args], capture_output=True, text=True,
                          timeout=60)


def _is_up(name: str) -> bool:
    return bool(int(Path(f"/sys/class/net/{name}/flags").read_text(), 16) & 0x1)


@pytest.fixture
def fresh_name() -> Iterator[str]:
    """An interface name that does not exist yet; deleted after the test if it was created."""
    name = f"vct{uuid.uuid4().hex[:8]}"
    yield name
    subprocess.run(["ip", "link", "del", name], capture_output=True)


def test_creates_then_is_idempotent(fresh_name: str) -> None:
    first, second = _setup(fresh_name), _setup(fresh_name)
    assert (first.returncode, second.returncode) == (0, 0), (first.stderr, second.stderr)
    assert "created and up" in first.stdout
    assert "already up" in second.stdout
    assert _is_up(fresh_name)
    kind = subprocess.run(["ip", "-details", "link", "show", fresh_name], capture_output=True,
                          text=True, check=True).stdout
    assert "vcan" in kind.split()


def test_raises_an_existing_interface_that_is_down(fresh_name: str) -> None:
    assert _setup(fresh_name).returncode == 0
    subprocess.run(["ip", "link", "set", "down", fresh_name], check=True)
    assert not _is_up(fresh_name)
    proc = _setup(fresh_name)
    assert proc.returncode == 0 and "now up" in proc.stdout, proc.stderr
    assert _is_up(fresh_name)


def test_recreates_vcan0_usable_by_python_can(vcan_channel: str, candump) -> None:
    subprocess.run(["ip", "link", "del", vcan_channel], check=True)
    proc = _setup()  # no argument: vcan0
    assert proc.returncode == 0 and "created and up" in proc.stdout, proc.stderr
    capture = candump()
    with can.Bus(interface="socketcan", channel=vcan_channel) as bus:
        bus.send(can.Message(arbitration_id=0x7E0, data=b"\xca\xfe", is_extended_id=False))
    assert [(f.arbitration_id, f.data) for f in capture.stop()] == [(0x7E0, b"\xca\xfe")]


def test_refuses_an_interface_that_is_not_vcan() -> None:
    proc = _setup("lo")
    assert proc.returncode == 1
    assert "lo exists but is not a vcan interface" in proc.stderr
    assert _is_up("lo")


def test_without_root_says_to_use_sudo(fresh_name: str) -> None:
    proc = _setup(fresh_name, prefix=tuple(NOBODY))
    assert proc.returncode == 1
    assert f"needs root: run sudo tools/setup-vcan {fresh_name}" in proc.stderr
    assert not Path(f"/sys/class/net/{fresh_name}").exists()


def test_without_root_an_up_interface_is_fine(vcan_channel: str) -> None:
    proc = _setup(vcan_channel, prefix=tuple(NOBODY))
    assert proc.returncode == 0 and "already up" in proc.stdout, proc.stderr
