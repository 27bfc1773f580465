"""The vcan tooling itself, from the host: candump line parsing, tools/setup-vcan without CAN in the
kernel, tools/vcan-vm's messages, its job script (argv, environment and exit status through
/bin/sh), and (marker `vm`: they boot the VM) a real round trip and the timeout."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.helpers import REPO
from tests.tools_support import require_tool
from tests.vcan_support import CandumpFrame, parse_candump_line

sys.path.insert(0, str(REPO / "tools"))
from vcan_vm_run import job_script  # noqa: E402

VCAN_VM = REPO / "tools" / "vcan-vm"
SETUP_VCAN = REPO / "tools" / "setup-vcan"


@pytest.mark.parametrize("line, frame", [
    ("(1700000000.123456) vcan0 123#DEADBEEF",
     CandumpFrame(1700000000.123456, "vcan0", 0x123, False, False, b"\xde\xad\xbe\xef")),
    ("(1.000000) vcan1 1ABCDEF0#01", CandumpFrame(1.0, "vcan1", 0x1ABCDEF0, True, False, b"\x01")),
    ("(2.5) vcan0 000#", CandumpFrame(2.5, "vcan0", 0, False, False, b"")),
    ("(3.0) vcan0 7FF#R", CandumpFrame(3.0, "vcan0", 0x7FF, False, True, b"")),
    ("(4.0) vcan0 00000001#", CandumpFrame(4.0, "vcan0", 1, True, False, b"")),
])
def test_parse_candump_line(line: str, frame: CandumpFrame) -> None:
    assert parse_candump_line(line) == frame


@pytest.mark.parametrize("line", ["", "vcan0 123#00", "(1.0) vcan0 123##100", "(1.0) vcan0 12#0"])
def test_parse_candump_line_rejects_other_lines(line: str) -> None:
    with pytest.raises(ValueError):
        parse_candump_line(line)


def _vcan_module_loadable() -> bool:
    return Path("/sys/module/vcan").exists() or subprocess.run(
        ["modprobe", "-n", "vcan"], capture_output=True).returncode == 0


@pytest.mark.skipif(os.geteuid() != 0, reason="as root only")
def test_setup_vcan_without_the_module_names_the_vm_fix() -> None:
    require_tool("modprobe", "apt-get install kmod (tools/vcan-vm --install)")
    if _vcan_module_loadable():
        pytest.skip("this kernel has the vcan module")
    proc = subprocess.run([str(SETUP_VCAN), "vcan0"], capture_output=True, text=True)
    assert proc.returncode == 1
    assert "has no vcan module" in proc.stderr and "tools/vcan-vm --install" in proc.stderr
    assert not Path("/sys/class/net/vcan0").exists()


def _vcan_vm(*args: str, **kwargs) -> subprocess.CompletedProcess:
    return subprocess.run([str(VCAN_VM), *args], capture_output=True, text=True, timeout=900,
                          **kwargs)


@pytest.mark.parametrize("args, status, needle", [
    (("check",), 1, "run tools/vcan-vm --install"),
    (("run", "--", "true"), 125, "run tools/vcan-vm --install"),
    (("run",), 2, "run needs a command"),
])
def test_vcan_vm_without_an_image_says_how_to_install(tmp_path: Path, args: tuple[str, ...],
                                                      status: int, needle: str) -> None:
    proc = _vcan_vm("--cache", str(tmp_path), *args)
    assert proc.returncode == status, proc.stderr
    assert needle in proc.stderr
    assert "Traceback" not in proc.stderr


def test_vcan_vm_check_without_qemu_says_how_to_install() -> None:
    proc = subprocess.run([sys.executable, str(VCAN_VM), "check"], capture_output=True, text=True,
                          env=dict(os.environ, PATH="/nonexistent"), timeout=60)
    assert proc.returncode == 1
    assert "qemu-system-x86_64 not found: run tools/vcan-vm --install" in proc.stderr


_TEXT = st.text(st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"),
                max_size=20)


@settings(max_examples=30, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(args=st.lists(_TEXT, max_size=4), value=_TEXT, status=st.integers(0, 255))
def test_job_script_passes_argv_env_cwd_and_status_exactly(tmp_path: Path, args: list[str],
                                                           value: str, status: int) -> None:
    job = tmp_path / "job"
    job.mkdir(exist_ok=True)
    for name in ("stdout", "stderr", "rc", "started"):
        (job / name).unlink(missing_ok=True)
    probe = ("import json, os, sys; print(json.dumps([sys.argv[1:], dict(os.environ), "
             "os.getcwd()])); sys.exit(int(os.environ['STATUS']))")
    # LC_ALL set: with a C locale Python itself would add LC_CTYPE (PEP 538).
    env = {"PATH": os.environ["PATH"], "LC_ALL": "C.UTF-8", "ODD": value, "STATUS": str(status)}
    script = job_script(job, (sys.executable, "-c", probe, *args), str(tmp_path), env)
    subprocess.run(["/bin/sh", "-c", script], check=True, timeout=60)
    seen_args, seen_env, seen_cwd = json.loads((job / "stdout").read_text())
    assert seen_args == args
    assert {k: seen_env[k] for k in env} == env and seen_env.keys() <= env.keys() | {"PWD"}
    assert seen_cwd == str(tmp_path)
    assert int((job / "rc").read_text()) == status and (job / "started").exists()


@pytest.mark.vm
@pytest.mark.slow
def test_vcan_vm_runs_a_command_with_vcan0_and_passes_everything_through(tmp_path: Path) -> None:
    command = ('echo "out $OMNISTREAM_IN_VM $ODD"; pwd; echo err >&2; '
               'cat /sys/class/net/vcan0/type; echo written > result.txt; exit 7')
    proc = _vcan_vm("run", "--", "sh", "-c", command, cwd=tmp_path,
                    env=dict(os.environ, ODD="a b'c\"d"))
    assert proc.returncode == 7, proc.stderr
    assert proc.stdout.splitlines() == ["out 1 a b'c\"d", str(tmp_path), "280"]  # ARPHRD_CAN
    assert proc.stderr.splitlines() == ["err"]
    assert (tmp_path / "result.txt").read_text() == "written\n"


@pytest.mark.vm
@pytest.mark.slow
def test_vcan_vm_kills_the_vm_on_timeout() -> None:
    proc = _vcan_vm("run", "--timeout", "3", "--", "sleep", "600")
    assert proc.returncode == 124
    assert "timed out after 3 s; the VM was killed" in proc.stderr


def _pytest(*args: str, **env: str) -> subprocess.CompletedProcess:
    """This suite's pytest on a selection, in a subprocess with extra environment."""
    return subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", *args],
                          cwd=REPO, capture_output=True, text=True, timeout=300,
                          env={**os.environ, "OMNISTREAM_REQUIRE_VCAN": "0", **env})


_ROUND_TRIP = ("tests/test_vcan_raw.py", "-k", "round_trips")
_VM_ROUND_TRIP = ("tests/test_vcan_tools.py", "-k", "runs_a_command")


def _vm_check_reason(env: dict[str, str]) -> str:
    """What `tools/vcan-vm check` says is missing with ``env`` (its first line): the reason a `vm`
    test gives, whichever it is on this machine (no qemu, or no image in the cache)."""
    check = subprocess.run([str(VCAN_VM), "check"], capture_output=True, text=True, timeout=120,
                           env={**os.environ, **env})
    assert check.returncode != 0, "an empty cache must fail the check"
    return check.stderr.strip().splitlines()[0]


@pytest.mark.parametrize("selection, env, reason", [
    (_ROUND_TRIP, {"OMNISTREAM_VCAN_CHANNEL": "vcannone"},
     "vcannone is not up here: run `sudo tools/setup-vcan`"),
    (_VM_ROUND_TRIP, {"OMNISTREAM_VM_CACHE": "{tmp}"}, None),
], ids=["vcan", "vm"])
def test_a_vcan_or_vm_test_skips_naming_the_fix_and_fails_when_required(
        tmp_path: Path, selection: tuple[str, ...], env: dict[str, str], reason: str | None) -> None:
    env = {key: value.format(tmp=tmp_path) for key, value in env.items()}
    if reason is None:  # the VM's: qemu missing here, or (qemu installed) no image in {tmp}
        reason = _vm_check_reason(env)
        assert "run tools/vcan-vm --install" in reason, reason
        assert shutil.which("qemu-system-x86_64") is None or str(tmp_path) in reason, reason
    skipped = _pytest(*selection, **env)
    assert skipped.returncode == 0, skipped.stdout
    assert "1 skipped" in skipped.stdout and reason in skipped.stdout
    required = _pytest(*selection, **env, OMNISTREAM_REQUIRE_VCAN="1")
    assert required.returncode == 1, required.stdout
    assert "1 error" in required.stdout
    assert "OMNISTREAM_REQUIRE_VCAN=1 forbids" in required.stdout and reason in required.stdout
