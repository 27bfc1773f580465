"""omnistream as a user installs it: a wheel built from this tree (``pip wheel``), installed into a
fresh virtual environment, run from outside the checkout (no PYTHONPATH): the README's quick tour
from ``omnistream plan`` through ``python -m firmware_protocol emulate --pty`` (which compiles the C
receiver from the sources the wheel ships) and ``omnistream stream --serial`` against it.

The venv sees the system's site-packages (numpy, python-can, pyserial are not downloaded again);
its own site-packages, holding the wheel, come first, which the test checks."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from tests.emulator_support import MOVING_END, Reaper, read_trace, summary_counts
from tests.helpers import REPO
from tests.tools_support import require_cc

pytestmark = pytest.mark.slow

SHIPPED = ("pyproject.toml", "README.md", "streamer", "firmware_protocol")


def user_env(tmp: Path) -> dict[str, str]:
    """The environment of a user's shell: no PYTHONPATH into the checkout, a cache of its own
    (the emulator is compiled from the installed sources, not found in a cache built here)."""
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME")}
    env["XDG_CACHE_HOME"] = str(tmp / "cache")
    env["MPLBACKEND"] = "Agg"
    return env


@pytest.fixture(scope="module")
def venv(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A venv with the wheel of this tree installed; returns its bin directory."""
    tmp = tmp_path_factory.mktemp("installed")
    src = tmp / "src"  # a copy: pip builds in the source tree (build/, *.egg-info)
    src.mkdir()
    for name in SHIPPED:
        if (REPO / name).is_dir():
            shutil.copytree(REPO / name, src / name,
                            ignore=shutil.ignore_patterns("__pycache__", "*.pyc"))
        else:
            shutil.copy2(REPO / name, src / name)
    wheels = tmp / "wheels"
    run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(wheels), str(src)], tmp)
    (wheel,) = wheels.glob("omnistream-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    for c_file in os.listdir(REPO / "firmware_protocol" / "c"):
        assert f"firmware_protocol/c/{c_file}" in names, c_file  # every C source is shipped
    env_dir = tmp / "venv"
    run([sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", str(env_dir)], tmp)
    python = env_dir / "bin" / "python"
    run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps",
         str(wheel)], tmp)
    return env_dir / "bin"


def run(argv: list[str], cwd: Path, timeout: float = 300.0) -> subprocess.CompletedProcess:
    proc = subprocess.run(argv, cwd=cwd, env=user_env(cwd), capture_output=True, text=True,
                          timeout=timeout)
    assert proc.returncode == 0, (argv, proc.stdout, proc.stderr)
    return proc


def test_the_installed_package_is_the_wheel_not_the_checkout(venv: Path, tmp_path: Path) -> None:
    proc = run([str(venv / "python"), "-c", "import firmware_protocol, streamer; "
                "print(firmware_protocol.__file__); print(streamer.__file__)"], tmp_path)
    for line in proc.stdout.splitlines():
        assert str(venv.parent) in line and str(REPO) not in line, line


def test_the_quick_tour_from_the_wheel_plan_emulate_pty_stream(venv: Path, tmp_path: Path) -> None:
    require_cc()
    (tmp_path / "mission.toml").write_text(MOVING_END)
    run([str(venv / "omnistream"), "plan", "mission.toml", "-o", "table.npz"], tmp_path)
    reaper = Reaper()
    try:
        emulator = reaper.add(subprocess.Popen(
            [str(venv / "python"), "-m", "firmware_protocol", "emulate", "--pty", "fw",
             "--wheels", "3", "--log", "ticks.csv"], cwd=tmp_path, env=user_env(tmp_path),
            stderr=subprocess.PIPE, text=True))
        banner = emulator.stderr.readline()  # after the build from the installed sources
        assert "running on pty fw -> /dev/pts/" in banner, (banner, emulator.stderr.read())
        stream = run([str(venv / "omnistream"), "stream", "table.npz", "--serial", "fw", "--quiet",
                      "--max-skipped", "none"], tmp_path, timeout=300)
        assert "verdict" in stream.stdout, stream.stdout
        emulator.send_signal(signal.SIGTERM)
        _, err = emulator.communicate(timeout=60)
    finally:
        reaper.reap()
    assert emulator.returncode == 128 + signal.SIGTERM, err
    counts = summary_counts(err.strip().splitlines()[-1])
    trace = read_trace(tmp_path / "ticks.csv", 3)
    assert counts["ticks"] == len(trace.state) and counts["applied"] > 0, counts
    assert trace.state[-1] == "DISARMED" and counts["stops"] >= 1  # the stream ended with STOP
    assert not os.path.lexists(tmp_path / "fw")  # the emulator removed its link
    assert list((tmp_path / "cache" / "omnistream" / "emulator").glob("*/omni_emulator"))
