"""pytest configuration shared by every test module, and the plumbing of the `vcan` marker.

Tests marked `vcan` need real SocketCAN.  Where they run, decided once per session:

* host: `vcan0` is up here (a Linux host after `sudo tools/setup-vcan`, or inside the VM): they
  simply run.
* VM: no vcan0, but `tools/vcan-vm check` passes.  The first vcan item boots ONE VM running
  `python -m pytest -p no:cacheprovider <every selected vcan node id>` in this tree; inside it
  this conftest serialises each test report to a file ($OMNISTREAM_VCAN_REPORT), and the host
  replays those reports as the outcome of its own items (tracebacks included), then prints the
  VM's timing in the summary.  Nothing of a vcan item runs on the host, not even its fixtures.
* neither: the items are skipped, naming the fix (`tools/vcan-vm --install`).

With OMNISTREAM_REQUIRE_VCAN=1 (set by .ci/run) a vcan item that skips, for whatever reason, fails.
The fixtures `vcan_channel` and `candump` come from tests/vcan_support.py.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

import pytest

from tests.vcan_support import VCAN_CHANNEL, candump, vcan_available, vcan_channel  # noqa: F401

os.environ.setdefault("MPLBACKEND", "Agg")

REPO = Path(__file__).resolve().parent.parent
VCAN_VM = REPO / "tools" / "vcan-vm"
REPORT_ENV = "OMNISTREAM_VCAN_REPORT"
FIX = ("run `sudo tools/setup-vcan` on a Linux host with CAN, or `tools/vcan-vm --install` to run "
       "them in a VM")


def _require_vcan() -> bool:
    return os.environ.get("OMNISTREAM_REQUIRE_VCAN") == "1"


def _forbid_skip(report: pytest.TestReport) -> None:
    """Under OMNISTREAM_REQUIRE_VCAN=1 turn a skipped vcan report into a failure."""
    if report.skipped and _require_vcan() and not hasattr(report, "wasxfail"):
        reason = report.longrepr[2] if isinstance(report.longrepr, tuple) else report.longrepr
        report.outcome = "failed"
        report.longrepr = (f"vcan test skipped, which OMNISTREAM_REQUIRE_VCAN=1 forbids: {reason}")


def _seconds(value_s: float | None) -> str:
    return "? s" if value_s is None else f"{value_s:.1f} s"


class VcanPlugin:
    """Decides where vcan items run, and runs them in the VM when that is the place."""

    def __init__(self, config: pytest.Config) -> None:
        self.config = config
        self.mode = "none"  # host | vm | missing | broken
        self.reason = ""
        self.vm_items: list[pytest.Item] = []
        self.vm_result: dict[str, Any] | None = None

    @pytest.hookimpl(trylast=True)  # after -m/-k deselection: only selected items go to the VM
    def pytest_collection_modifyitems(self, items: list[pytest.Item]) -> None:
        vcan_items = [item for item in items if item.get_closest_marker("vcan")]
        if not vcan_items:
            return
        if vcan_available():
            self.mode = "host"
        elif os.environ.get("OMNISTREAM_IN_VM") == "1":
            self.mode, self.reason = "broken", f"inside the VM but {VCAN_CHANNEL} is not up"
        else:
            check = subprocess.run([str(VCAN_VM), "check"], capture_output=True, text=True)
            if check.returncode == 0:
                self.mode, self.vm_items = "vm", vcan_items
            else:
                why = (check.stderr.strip().splitlines() or ["vcan-vm: no VM"])[0]
                why = why.removeprefix("vcan-vm: ").split(": run ")[0]
                self.mode = "missing"
                self.reason = f"no {VCAN_CHANNEL} on this host and {why}"

    @pytest.hookimpl(tryfirst=True)
    def pytest_runtest_setup(self, item: pytest.Item) -> None:
        if item.get_closest_marker("vcan") is None:
            return
        if self.mode == "broken":
            pytest.fail(self.reason)
        if self.mode == "missing":
            pytest.skip(f"{self.reason}; {FIX}")

    @pytest.hookimpl(wrapper=True)
    def pytest_runtest_makereport(self, item: pytest.Item, call: pytest.CallInfo):
        report = yield
        if item.get_closest_marker("vcan") is not None:
            _forbid_skip(report)
        return report

    def pytest_runtest_logreport(self, report: pytest.TestReport) -> None:
        """Inside the VM: append each report for the host to replay."""
        path = os.environ.get(REPORT_ENV)
        if path and os.environ.get("OMNISTREAM_IN_VM") == "1":
            data = self.config.hook.pytest_report_to_serializable(config=self.config,
                                                                  report=report)
            with open(path, "a", encoding="utf-8") as sink:
                sink.write(json.dumps(data) + "\n")

    @pytest.hookimpl(tryfirst=True)
    def pytest_runtest_protocol(self, item: pytest.Item,
                                nextitem: pytest.Item | None) -> bool | None:
        if self.mode != "vm" or item not in self.vm_items:
            return None
        if self.vm_result is None:
            self.vm_result = self._run_vm()
        item.ihook.pytest_runtest_logstart(nodeid=item.nodeid, location=item.location)
        for report in self.vm_result["reports"].get(item.nodeid) or [self._missing_report(item)]:
            _forbid_skip(report)
            item.ihook.pytest_runtest_logreport(report=report)
        item.ihook.pytest_runtest_logfinish(nodeid=item.nodeid, location=item.location)
        return True

    def _run_vm(self) -> dict[str, Any]:
        tmp = Path(tempfile.mkdtemp(prefix="omnistream-vcan-"))
        report_path, timing_path = tmp / "reports.jsonl", tmp / "timing.json"
        argv = [str(VCAN_VM), "run", "--timing-json", str(timing_path), "--", sys.executable,
                "-m", "pytest", "-p", "no:cacheprovider", "-p", "hypothesis.extra.pytestplugin",
                "-q", f"--basetemp={tmp / 'basetemp'}", *[item.nodeid for item in self.vm_items]]
        # Only the plugins the project's tests use: every import costs seconds under TCG (all the
        # autoloaded plugins of this machine took 31 s to collect against 13 s without).
        env = dict(os.environ, PYTEST_DISABLE_PLUGIN_AUTOLOAD="1", **{REPORT_ENV: str(report_path)})
        try:
            proc = subprocess.run(argv, cwd=self.config.rootpath, env=env, capture_output=True,
                                  text=True)
            reports: dict[str, list[pytest.TestReport]] = {}
            if report_path.exists():
                for line in report_path.read_text(encoding="utf-8").splitlines():
                    report = self.config.hook.pytest_report_from_serializable(
                        config=self.config, data=json.loads(line))
                    if isinstance(report.longrepr, list):  # a skip's (path, line, reason)
                        report.longrepr = tuple(report.longrepr)
                    reports.setdefault(report.nodeid, []).append(report)
            timing = json.loads(timing_path.read_text()) if timing_path.exists() else {}
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        return {"reports": reports, "timing": timing, "status": proc.returncode,
                "output": proc.stdout + proc.stderr}

    def _missing_report(self, item: pytest.Item) -> pytest.TestReport:
        assert self.vm_result is not None
        tail = "\n".join(self.vm_result["output"].splitlines()[-40:])
        message = (f"{item.nodeid} did not report from the VM (tools/vcan-vm exit status "
                   f"{self.vm_result['status']}); VM output:\n{tail}")
        return pytest.TestReport(item.nodeid, item.location, {}, "failed", message, "call")

    def pytest_terminal_summary(self, terminalreporter: Any) -> None:
        if self.mode == "host":
            terminalreporter.write_line(f"vcan: tests ran on this host's {VCAN_CHANNEL}")
        elif self.vm_result is not None:
            timing = self.vm_result["timing"]
            terminalreporter.write_line(
                f"vcan: {len(self.vm_items)} tests ran in one VM boot (tools/vcan-vm): "
                f"vcan0 up {_seconds(timing.get('ready_after_s'))} after qemu start, "
                f"VM total {_seconds(timing.get('total_s'))}, "
                f"exit status {self.vm_result['status']}")
        elif self.mode in ("missing", "broken"):
            terminalreporter.write_line(f"vcan: not run: {self.reason}; {FIX}")


def pytest_configure(config: pytest.Config) -> None:
    config.pluginmanager.register(VcanPlugin(config), "omnistream-vcan")
