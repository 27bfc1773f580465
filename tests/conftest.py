"""pytest configuration shared by every test module: the `vcan` and `vm` markers.

* `vcan`: needs real SocketCAN on vcan0 ($OMNISTREAM_VCAN_CHANNEL).  These tests run wherever
  vcan0 is up: a Linux host after `sudo tools/setup-vcan`, or inside the VM of `tools/vcan-vm`,
  where `tools/test` runs `tools/vcan-vm run -- python3 -m pytest -m vcan` on hosts whose kernel
  has no CAN (that run's output and exit status are the result).  Elsewhere they skip, naming the
  fix.
* `vm`: boots the VM itself (the tests of tools/vcan-vm).  They run on the host, beside the fast
  suite, when `tools/vcan-vm check` passes, and skip otherwise.  They are a group of their own, not
  part of `vcan`, because a VM cannot be booted from inside the VM.

Under OMNISTREAM_REQUIRE_VCAN=1 (set by .ci/run) a `vcan` or `vm` test that skips, for whatever
reason, fails.  The fixtures `vcan_channel` and `candump` come from tests/vcan_support.py.

A test that needs another program or an optional module (socat, a C compiler, arm-none-eabi-gcc,
matplotlib, ...) asks tests/tools_support.py (`require_tool`, `require_module`, the fixtures
`cc_tool`, `gcc_tool`, `socat_tool`): it skips naming the fix, and under OMNISTREAM_REQUIRE_VCAN=1,
where CI has installed them all, fails.
"""

from __future__ import annotations

import functools
import os
import subprocess
from collections.abc import Generator

import pytest

from tests.helpers import REPO
from tests.vcan_support import VCAN_CHANNEL, candump, vcan_available, vcan_channel  # noqa: F401
from tests.tools_support import cc_tool, gcc_tool, socat_tool  # noqa: F401 (fixtures)

os.environ.setdefault("MPLBACKEND", "Agg")

GROUPS = ("vcan", "vm")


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


@pytest.hookimpl(tryfirst=True)
def pytest_runtest_setup(item: pytest.Item) -> None:
    if item.get_closest_marker("vcan") and not vcan_available():
        pytest.skip(f"{VCAN_CHANNEL} is not up here: run `sudo tools/setup-vcan` on a Linux host "
                    f"with CAN, or `tools/vcan-vm --install` once and then `tools/test`, which "
                    f"runs these tests in a VM")
    if item.get_closest_marker("vm") and _vm_missing():
        pytest.skip(_vm_missing())


@pytest.hookimpl(wrapper=True)
def pytest_runtest_makereport(item: pytest.Item,
                              call: pytest.CallInfo) -> Generator[None, pytest.TestReport,
                                                                  pytest.TestReport]:
    """Under OMNISTREAM_REQUIRE_VCAN=1 a skipped `vcan` or `vm` test is a failure."""
    report = yield
    if (report.skipped and os.environ.get("OMNISTREAM_REQUIRE_VCAN") == "1"
            and not hasattr(report, "wasxfail")
            and any(item.get_closest_marker(group) for group in GROUPS)):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        reason = str(reason).removeprefix("Skipped: ")
        report.outcome = "failed"
        report.longrepr = f"skipped, which OMNISTREAM_REQUIRE_VCAN=1 forbids: {reason}"
    return report
