"""`tools/vcan-vm run -- CMD...`: boot the cached kernel under qemu, run CMD there, pass its output
and exit status through.

The guest mounts the host's root over 9p and chroots into it (`vcan_vm_init.sh`), so CMD runs with
the host's own Python, venv and files, in the current directory and with the current environment
(plus OMNISTREAM_IN_VM=1, and TMPDIR=/dev/shm, a guest tmpfs).  Command, output and exit status
travel through files in a job directory, never through the serial console, which only carries boot
messages (shown when the VM fails).
"""

from __future__ import annotations

import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import BinaryIO

from vcan_vm_install import VmImage

EXIT_TIMEOUT = 124  # like timeout(1)
EXIT_VM_FAILED = 125
POLL_S = 0.1


class VmError(RuntimeError):
    """The VM could not be started or did not report an exit status."""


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


class _Tail:
    """Copies what the guest appends to a job file onto one of our own streams."""

    def __init__(self, path: Path, sink: BinaryIO) -> None:
        path.touch()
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


def _boot_and_wait(image: VmImage, job: Path, memory_mib: int, timeout_s: float) -> None:
    """Run qemu until it powers off, streaming the command's output; TimeoutError kills it."""
    tails = [_Tail(job / "stdout", sys.stdout.buffer), _Tail(job / "stderr", sys.stderr.buffer)]
    t0 = time.monotonic()
    with open(job / "qemu.log", "wb") as qemu_log:
        qemu = subprocess.Popen(qemu_argv(image, job, memory_mib), stdin=subprocess.DEVNULL,
                                stdout=qemu_log, stderr=qemu_log)
    try:
        while qemu.poll() is None:
            if time.monotonic() - t0 > timeout_s:
                raise TimeoutError
            for tail in tails:
                tail.pump()
            time.sleep(POLL_S)
    finally:
        if qemu.poll() is None:
            qemu.kill()
            qemu.wait()
        for tail in tails:
            tail.close()


def run_in_vm(image: VmImage, argv: tuple[str, ...], timeout_s: float,
              memory_mib: int = 1024) -> int:
    """Boot the VM, run `argv` there and return its exit status.

    Raises VmError (qemu missing, VM died without a status) and TimeoutError (VM killed).
    """
    if shutil.which("qemu-system-x86_64") is None:
        raise VmError("qemu-system-x86_64 not found: run tools/vcan-vm --install")
    job = Path(tempfile.mkdtemp(prefix="omnistream-vm-job-"))
    try:
        if any(ch.isspace() for ch in str(job)):
            raise VmError(f"job directory {job} contains whitespace: set TMPDIR to a plain path")
        # TMPDIR goes to the guest's own tmpfs: 9p cannot operate on an open file once it is
        # unlinked, which is what tempfile.TemporaryFile (and so pytest's capture) relies on.
        env = dict(os.environ, OMNISTREAM_IN_VM="1", TMPDIR="/dev/shm")
        (job / "run.sh").write_text(job_script(job, argv, os.getcwd(), env))
        _boot_and_wait(image, job, memory_mib, timeout_s)
        try:
            return int((job / "rc").read_text())
        except (OSError, ValueError):
            raise VmError("the VM stopped without reporting the command's exit status; console:\n"
                          + _tail_text(job / "console.log") + "\nqemu:\n"
                          + _tail_text(job / "qemu.log")) from None
    finally:
        shutil.rmtree(job, ignore_errors=True)


def run_main(image: VmImage | None, cache_dir: Path, argv: tuple[str, ...],
             timeout_s: float, memory_mib: int) -> int:
    """CLI body of `run`: the command's exit status, or 124 on timeout, 125 if the VM failed."""
    if image is None:
        print(f"vcan-vm: no VM kernel in {cache_dir}: run tools/vcan-vm --install",
              file=sys.stderr)
        return EXIT_VM_FAILED
    # SIGTERM is turned into an exception so the finally clauses kill qemu and remove the job.
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    try:
        return run_in_vm(image, argv, timeout_s, memory_mib)
    except TimeoutError:
        print(f"vcan-vm: timed out after {timeout_s:g} s; the VM was killed "
              f"(raise it with --timeout or OMNISTREAM_VM_TIMEOUT)", file=sys.stderr)
        return EXIT_TIMEOUT
    except VmError as err:
        print(f"vcan-vm: {err}", file=sys.stderr)
        return EXIT_VM_FAILED
