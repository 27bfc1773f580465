"""`tools/vcan-vm run -- CMD...`: boot the cached kernel under qemu, run CMD there, pass its output
and exit status through.

The guest mounts the host's root over 9p and chroots into it (`vcan_vm_init.sh`), so CMD runs with
the host's own Python, venv and files, in the current directory and with the current environment
(plus OMNISTREAM_IN_VM=1, and TMPDIR=/dev/shm, a guest tmpfs).  Command, environment and exit
status travel through files in a job directory, never through the serial console, which only
carries boot messages (shown on failure).
"""

from __future__ import annotations

import json
import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from vcan_vm_install import VmImage

EXIT_TIMEOUT = 124  # like timeout(1)
EXIT_VM_FAILED = 125
POLL_S = 0.1


class VmError(RuntimeError):
    """The VM could not be started or did not report an exit status."""


@dataclass(frozen=True)
class RunOptions:
    """How to run one command in the VM."""

    argv: tuple[str, ...]
    timeout_s: float
    memory_mib: int = 1024
    keep_job: bool = False
    timing_path: Path | None = None


@dataclass(frozen=True)
class RunResult:
    """Exit status of the command and wall-clock figures of the VM run."""

    exit_status: int
    boot_uptime_s: float | None  # guest clock when init has raised vcan0
    ready_after_s: float | None  # host wall time from qemu start to the same moment
    started_after_s: float | None  # host wall time from qemu start to the command starting
    total_s: float


def qemu_argv(image: VmImage, job: Path, memory_mib: int) -> list[str]:
    """The qemu command line: TCG (a KVM guest hangs on these hosts), no devices but 9p + serial."""
    append = f"console=ttyS0 panic=-1 quiet loglevel=3 omnistream.job={job}"
    return ["qemu-system-x86_64", "-accel", "tcg", "-cpu", "max", "-m", str(memory_mib),
            "-smp", "1", "-nodefaults", "-no-user-config", "-display", "none", "-no-reboot",
            "-serial", f"file:{job / 'console.log'}",
            "-kernel", str(image.kernel), "-initrd", str(image.initrd), "-append", append,
            "-fsdev", "local,id=hostroot,path=/,security_model=passthrough,multidevs=remap",
            "-device", "virtio-9p-pci,fsdev=hostroot,mount_tag=hostroot"]


def job_script(job: Path, argv: tuple[str, ...], cwd: str, env: dict[str, str]) -> str:
    """The POSIX sh script the guest runs in its chroot of the host root (a shell, not Python,
    because every Python start-up costs seconds under TCG)."""
    q = shlex.quote
    assignments = " ".join(q(f"{key}={value}") for key, value in env.items())
    return (f": > {q(str(job / 'started'))}\n"
            f"{{ cd {q(cwd)} && env -i {assignments} {' '.join(map(q, argv))}; }} "
            f"</dev/null >>{q(str(job / 'stdout'))} 2>>{q(str(job / 'stderr'))}\n"
            f"echo $? > {q(str(job / 'rc.tmp'))} && "
            f"mv {q(str(job / 'rc.tmp'))} {q(str(job / 'rc'))}\n")


def _write_job(job: Path, argv: tuple[str, ...]) -> None:
    # TMPDIR goes to the guest's own tmpfs: 9p cannot operate on an open file once it is
    # unlinked, which is what tempfile.TemporaryFile (and so pytest's capture) relies on.
    env = dict(os.environ, OMNISTREAM_IN_VM="1", TMPDIR="/dev/shm")
    (job / "run.sh").write_text(job_script(job, argv, os.getcwd(), env))
    for name in ("stdout", "stderr"):
        (job / name).touch()


class _Tail:
    """Copies what the guest appends to a job file onto one of our own streams."""

    def __init__(self, path: Path, sink: BinaryIO) -> None:
        self._source = open(path, "rb")
        self._sink = sink

    def pump(self) -> None:
        chunk = self._source.read()
        if chunk:
            self._sink.write(chunk)
            self._sink.flush()

    def close(self) -> None:
        self.pump()
        self._source.close()


def _tail_text(path: Path, lines: int = 30) -> str:
    try:
        text = path.read_text(errors="replace")
    except OSError:
        return "(no output)"
    return "\n".join(text.replace("\r", "").splitlines()[-lines:]) or "(empty)"


def _read_float(path: Path) -> float | None:
    try:
        return float(path.read_text().strip())
    except (OSError, ValueError):
        return None


def _wait(qemu: subprocess.Popen, job: Path, timeout_s: float, t0: float) -> dict[str, float]:
    """Stream the command's output until qemu exits; returns when (wall s after t0) the job's
    marker files appeared."""
    tails = [_Tail(job / "stdout", sys.stdout.buffer), _Tail(job / "stderr", sys.stderr.buffer)]
    seen: dict[str, float] = {}
    try:
        while qemu.poll() is None:
            if time.monotonic() - t0 > timeout_s:
                qemu.kill()
                qemu.wait()
                raise TimeoutError
            for marker in ("boot_uptime_s", "started"):
                if marker not in seen and (job / marker).exists():
                    seen[marker] = time.monotonic() - t0
            for tail in tails:
                tail.pump()
            time.sleep(POLL_S)
    finally:
        for tail in tails:
            tail.close()
    return seen


def run_in_vm(image: VmImage, options: RunOptions) -> RunResult:
    """Boot the VM, run `options.argv` there and return its exit status.

    Raises VmError (qemu missing, VM died without a status) and TimeoutError (VM killed).
    """
    if shutil.which("qemu-system-x86_64") is None:
        raise VmError("qemu-system-x86_64 not found: run tools/vcan-vm --install")
    job = Path(tempfile.mkdtemp(prefix="omnistream-vm-job-"))
    if any(ch.isspace() for ch in str(job)):
        raise VmError(f"job directory {job} contains whitespace: set TMPDIR to a plain path")
    try:
        _write_job(job, options.argv)
        t0 = time.monotonic()
        with open(job / "qemu.log", "wb") as qemu_log:
            qemu = subprocess.Popen(qemu_argv(image, job, options.memory_mib),
                                    stdin=subprocess.DEVNULL, stdout=qemu_log, stderr=qemu_log)
        try:
            seen = _wait(qemu, job, options.timeout_s, t0)
        except BaseException:
            if qemu.poll() is None:
                qemu.kill()
                qemu.wait()
            raise
        status = _read_float(job / "rc")
        if status is None:
            raise VmError("the VM stopped without reporting the command's exit status; console:\n"
                          + _tail_text(job / "console.log") + "\nqemu:\n"
                          + _tail_text(job / "qemu.log"))
        return RunResult(int(status), _read_float(job / "boot_uptime_s"),
                         seen.get("boot_uptime_s"), seen.get("started"), time.monotonic() - t0)
    finally:
        if options.keep_job:
            print(f"vcan-vm: job files kept in {job}", file=sys.stderr)
        else:
            shutil.rmtree(job, ignore_errors=True)


def write_timing(path: Path, result: RunResult) -> None:
    """Write the run's figures as JSON (for the pytest plumbing's summary line)."""
    path.write_text(json.dumps({"exit_status": result.exit_status,
                                "boot_uptime_s": result.boot_uptime_s,
                                "ready_after_s": result.ready_after_s,
                                "started_after_s": result.started_after_s,
                                "total_s": result.total_s}) + "\n")


def _fmt(value_s: float | None) -> str:
    return "?" if value_s is None else f"{value_s:.1f}"


def run_main(image: VmImage | None, cache_dir: Path, options: RunOptions, verbose: bool) -> int:
    """CLI body of `run`: the command's exit status, or 124 on timeout, 125 if the VM failed."""
    if image is None:
        print(f"vcan-vm: no VM kernel in {cache_dir}: run tools/vcan-vm --install",
              file=sys.stderr)
        return EXIT_VM_FAILED
    # SIGTERM is turned into an exception so the finally clauses kill qemu and remove the job.
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    try:
        result = run_in_vm(image, options)
    except TimeoutError:
        print(f"vcan-vm: timed out after {options.timeout_s:g} s; the VM was killed "
              f"(raise it with --timeout or OMNISTREAM_VM_TIMEOUT)", file=sys.stderr)
        return EXIT_TIMEOUT
    except VmError as err:
        print(f"vcan-vm: {err}", file=sys.stderr)
        return EXIT_VM_FAILED
    if options.timing_path is not None:
        write_timing(options.timing_path, result)
    if verbose:
        print(f"vcan-vm: vcan0 up {_fmt(result.ready_after_s)} s after qemu start (guest clock "
              f"{_fmt(result.boot_uptime_s)} s), command started at "
              f"{_fmt(result.started_after_s)} s,"
              f" VM total {result.total_s:.1f} s", file=sys.stderr)
    return result.exit_status
