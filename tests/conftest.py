"""pytest configuration shared by every test module: the `vcan`, `vm` and `qemu` markers.

* `vcan`: needs real SocketCAN on vcan0 ($OMNISTREAM_VCAN_CHANNEL).  These tests run wherever
  vcan0 is up: a Linux host after `sudo tools/setup-vcan`, or inside the VM of `tools/vcan-vm`,
  where `tools/test` runs `tools/vcan-vm run -- python3 -m pytest -m vcan` on hosts whose kernel
  has no CAN (that run's output and exit status are the result).  Elsewhere they skip, naming the
  fix.
* `vm`: boots the VM itself (the tests of tools/vcan-vm).  They run on the host, beside the fast
  suite, when `tools/vcan-vm check` passes, and skip otherwise.  They are a group of their own, not
  part of `vcan`, because a VM cannot be booted from inside the VM.

* `qemu`: runs the receiver as ARM firmware under qemu-system-arm (firmware_protocol/qemu_target):
  needs qemu-system-arm, arm-none-eabi-gcc and its newlib; skipped, naming the apt packages,
  where one is missing.

Under OMNISTREAM_REQUIRE_VCAN=1 (set by .ci/run) a `vcan`, `vm` or `qemu` test that skips, for
whatever reason, fails.  The fixtures `vcan_channel` and `candump` come from tests/vcan_support.py.

A test that needs another program or an optional module (socat, a C compiler, arm-none-eabi-gcc,
matplotlib, ...) asks tests/tools_support.py (`require_tool`, `require_module`, the fixtures
`cc_tool`, `gcc_tool`, `socat_tool`): it skips naming the fix, and under OMNISTREAM_REQUIRE_VCAN=1,
where CI has installed them all, fails.
"""

from __future__ import annotations

import functools
import os
import shutil
import subprocess
from collections.abc import Generator

import pytest

from tests.helpers import REPO
from tests.vcan_support import VCAN_CHANNEL, candump, vcan_available, vcan_channel  # noqa: F401
from tests.tools_support import cc_tool, gcc_tool, socat_tool  # noqa: F401 (fixtures)

os.environ.setdefault("MPLBACKEND", "Agg")

GROUPS = ("vcan", "vm", "qemu")
QEMU_TOOLS = ("qemu-system-arm", "arm-none-eabi-gcc", "arm-none-eabi-size")


@functools.cache
def _vm_missing() -> str:
    """Why the VM cannot run here ('' when it can): the first line of `tools/vcan-vm check`."""
    if os.environ.get("OMNISTREAM_IN_VM") == "1":
        return "boots the VM of tools/vcan-vm: not from inside it"
    check = subprocess.run([str(REPO / "tools" / "vcan-vm"), "check"], capture_output=True,
                           text=True)
    if check.returncode == 0:
        return ""
    return (check.stderr.strip().splitlines() or ["vcan-vm: the VM is not installed"])[0]


@functools.cache
def _qemu_missing() -> str:
    """Why the QEMU target cannot run here ('' when it can)."""
    missing = [tool for tool in QEMU_TOOLS if shutil.which(tool) is None]
    if not missing:
        libc = subprocess.run(["arm-none-eabi-gcc", "-mcpu=cortex-m3", "-mthumb",
                               "--specs=nano.specs", "-print-file-name=libc_nano.a"],
                              capture_output=True, text=True).stdout.strip()
        missing = [] if os.path.isabs(libc) else ["newlib"]
    if not missing:
        return ""
    return (f"{', '.join(missing)} not installed: apt-get install qemu-system-arm "
            "gcc-arm-none-eabi libnewlib-arm-none-eabi")


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    if item.get_closest_marker("vcan") and not vcan_available():
        pytest.skip(f"{VCAN_CHANNEL} is not up here: run `sudo tools/setup-vcan` on a Linux host "
                    f"with CAN, or `tools/vcan-vm --install` once and then `tools/test`, which "
                    f"runs these tests in a VM")
    if item.get_closest_marker("vm") and _vm_missing():
        pytest.skip(_vm_missing())
    if item.get_closest_marker("qemu") and _qemu_missing():
        pytest.skip(_qemu_missing())


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item,
                              call: pytest.CallInfo) -> Generator[None, pytest.TestReport,
                                                                  pytest.TestReport]:
    """Under OMNISTREAM_REQUIRE_VCAN=1 a skipped `vcan`, `vm` or `qemu` test is a failure."""
    report = yield
    if (report.skipped and os.environ.get("OMNISTREAM_REQUIRE_VCAN") == "1"
            and not hasattr(report, "wasxfail")
            and any(item.get_closest_marker(group) for group in GROUPS)):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        reason = str(reason).removeprefix("Skipped: ")
        report.outcome = "failed"
        report.longrepr = f"skipped, which OMNISTREAM_REQUIRE_VCAN=1 forbids: {reason}"
    return report
