"""``python -m firmware_protocol emulate --target lm3s6965evb``: the receiver as ARM firmware.

The firmware of ``firmware/lm3s6965evb/`` (built by :mod:`.qemu_build`) runs under
``qemu-system-arm -M lm3s6965evb``: UART0, the omnistream link, is relayed to a pty this process
opens (``--pty PATH`` links PATH to it) or to the serial device ``--serial PATH``
(:mod:`.qemu_link`); UART1, the trace port, is a pair of FIFOs this process opens before QEMU
starts, so no record is lost.  Each TICK record becomes a CSV row of ``--log`` (t_ns from the
firmware's tick counter), written as it comes to a temporary file renamed at the end.
SIGINT/SIGTERM/SIGHUP/SIGQUIT or ``--duration`` send the firmware the halt command: it stops
ticking and reports its counters, which make the summary line.  QEMU runs in its own process group
with PR_SET_PDEATHSIG, and is terminated on every way out of :func:`run`.
"""

from __future__ import annotations

import ctypes
import dataclasses
import os
import secrets
import select
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import IO

from . import qemu_build as qb
from .definition import MAX_BASE_ID
from .emulator import BAUDS, EmulatorConfig, EmulatorError, _check_output, check_config
from .qemu_link import TracePort, Uart0Relay
from .qemu_records import RecordReader, check_boot, halt_command, summary

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)
BOOT_TIMEOUT_S = 60.0   # QEMU start and the BOOT record (a loaded machine, the VM)
HALT_TIMEOUT_S = 10.0   # the halt command to the END record
TRACE_EVERY_S = 0.02    # the trace port is read this often (QEMU writes it a byte at a time)
# QEMU's own remarks on parts of the board this firmware does not use
QEMU_NOISE = ("nic stellaris_enet.0 has no peer", "Timer with period zero, disabling")
PR_SET_PDEATHSIG = 1
NOINIT_ADDR = 0x2000FFC0  # the firmware's .noinit words (lm3s6965evb.ld): seeded per start


def check(cfg: EmulatorConfig) -> None:
    """Bad input (exit 2) before anything is built or started."""
    t = f"emulate --target {qb.TARGET}"
    if cfg.motor_options:
        raise EmulatorError(f"{t}: {cfg.motor_options[0]}: the ARM firmware has no motor model and "
                            "sends no FEEDBACK (fix: drop the motor options, or use --target host)")
    if cfg.link == "can":
        raise EmulatorError(f"{t}: --can: QEMU's {qb.TARGET} has no CAN controller (fix: --pty "
                            "PATH, or --serial PATH)")
    if cfg.link == "serial":
        check_config(cfg)
    else:
        _check_pty_path(cfg.path)
        if cfg.log_path is not None:
            _check_output(cfg.log_path, cfg.path)
    problem = qb.rate_problem(cfg.rate_mhz)
    if problem:
        raise EmulatorError(f"{t}: --rate {cfg.rate_hz:g}: {problem} (fix: e.g. --rate 100, 500 "
                            "or 1000)")
    if not 1 <= cfg.accel_step_lsb <= 0xFFFF:
        raise EmulatorError(f"{t}: --accel-step {cfg.accel_step_lsb}: must be 1..65535 LSB (fix: "
                            "use e.g. 40)")
    if not 0 <= cfg.base_id <= MAX_BASE_ID:
        raise EmulatorError(f"{t}: --base-id 0x{cfg.base_id:x}: must be 0..0x{MAX_BASE_ID:x} "
                            "(fix: use e.g. 0x100)")
    if cfg.baud not in BAUDS or cfg.baud > 3_000_000:
        raise EmulatorError(f"{t}: --baud {cfg.baud}: not a rate of the UART at 50 MHz (fix: one "
                            f"of {', '.join(str(b) for b in BAUDS if b <= 3_000_000)})")


def _check_pty_path(path: str) -> None:
    """PATH becomes a link to the new pty: it may only replace a link to a pty, or to nothing."""
    where = f"emulate: --pty {path}"
    if os.path.lexists(path):
        if not os.path.islink(path):
            raise EmulatorError(f"{where}: exists and is not a symbolic link (fix: name a new "
                                "path, e.g. /tmp/omni-fw; it is linked to the firmware's pty)")
        target = os.path.realpath(path)
        if os.path.exists(target) and not target.startswith("/dev/pts/"):
            raise EmulatorError(f"{where}: links to {target}, which is not a pty (fix: name a "
                                "new path, e.g. /tmp/omni-fw)")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent) or not os.access(parent, os.W_OK):
        raise EmulatorError(f"{where}: {parent} is not a writable directory (fix: create it or "
                            "name another place)")


def qemu_argv(qemu: str, elf: Path, uart0_fd: int, trace_chardev: str) -> list[str]:
    return [qemu, "-M", qb.TARGET, "-nodefaults", "-display", "none", "-monitor", "none",
            "-chardev", f"socket,id=u0,fd={uart0_fd}", "-serial", "chardev:u0",
            "-chardev", trace_chardev, "-serial", "chardev:u1", "-kernel", str(elf),
            # QEMU zeroes RAM; a power-up leaves noise in it: the firmware's boot id source
            "-device", f"loader,addr={NOINIT_ADDR:#x},data={secrets.randbits(64):#x},data-len=8"]


def _child_setup(parent: int, libc: ctypes.CDLL) -> None:
    """In QEMU's process before exec: its own process group (a terminal's Ctrl-C reaches this
    process, which halts the firmware first), killed when this process dies."""
    os.setpgid(0, 0)
    libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:  # the parent died before the prctl
        os._exit(1)


def run(cfg: EmulatorConfig) -> int:
    """Check, build, run QEMU until a signal or --duration; returns the exit status."""
    check(cfg)
    qemu = qb.tool(qb.QEMU)
    elf = qb.build(cfg)
    return Session(cfg, qemu, elf).run()


@dataclasses.dataclass
class ClockFit:
    """Ticks per wall second: the least-squares slope of (read time, last tick read), summed as
    the reads come.  A read comes up to TRACE_EVERY_S after its records, uniformly, which shifts
    every sample alike and leaves the slope."""

    n: int = 0
    t0: float = 0.0
    k0: int = 0
    span_s: float = 0.0
    sums: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)   # t, k, t*t, t*k

    def add(self, t: float, tick: int) -> None:
        if self.n == 0:
            self.t0, self.k0 = t, tick
        dt, dk = t - self.t0, tick - self.k0
        st, sk, stt, stk = self.sums
        self.sums = (st + dt, sk + dk, stt + dt * dt, stk + dt * dk)
        self.n += 1
        self.span_s = dt

    def rate(self) -> float | None:
        """None before half a second of samples."""
        st, sk, stt, stk = self.sums
        var = stt - st * st / self.n if self.n else 0.0
        if self.n < 3 or self.span_s < 0.5 or var <= 0.0:
            return None
        return (stk - st * sk / self.n) / var


class Session:
    """One QEMU run: the process, the UART0 relay, the trace reader and the log."""

    def __init__(self, cfg: EmulatorConfig, qemu: str, elf: Path) -> None:
        self.cfg, self.qemu, self.elf = cfg, qemu, elf
        self.reader = RecordReader(cfg.wheels)
        self.proc: subprocess.Popen[bytes] | None = None
        self.relay: Uart0Relay | None = None
        self.trace: TracePort | None = None
        self.trace_at = 0.0
        self.log: IO[str] | None = None
        self.tmp_log = f"{cfg.log_path}.tmp.{os.getpid()}" if cfg.log_path else None
        self.log_rows = 0
        self.signo = 0
        self.clock = ClockFit()
        self._qemu_out: bytes | None = b""   # None after QEMU closed its output

    def run(self) -> int:
        old = {s: signal.signal(s, self._on_signal) for s in SIGNALS}
        try:
            return self._run()
        except OSError as err:
            raise EmulatorError(f"emulate: {err}", code=1) from err
        finally:
            for s, handler in old.items():
                signal.signal(s, handler)
            self._cleanup()

    def _on_signal(self, signo: int, _frame: object) -> None:
        if self.signo:   # a second signal: no more waiting for the firmware
            self._kill()
        self.signo = signo

    def _run(self) -> int:
        if self.tmp_log:
            self.log = open(self.tmp_log, "w")
            self.log.write(",".join(["t_ns", "state", "seq",
                                     *(f"w{i}" for i in range(self.cfg.wheels))]) + "\n")
        self._start()
        self._wait_boot()
        self._banner()
        ok = self._stream()
        self._stop_qemu()
        self._finish_log()
        self._report()
        if not ok:
            return 1
        return 128 + self.signo if self.signo else 0

    def _start(self) -> None:
        self.relay = Uart0Relay(self.cfg.link, self.cfg.path, self.cfg.baud)
        self.trace = TracePort()
        if self.cfg.duration_s is not None:
            self.trace.write(halt_command(max(1, round(self.cfg.duration_s * self.cfg.rate_hz))))
        uart0 = self.relay.guest.fileno()
        libc = ctypes.CDLL(None, use_errno=True)
        parent = os.getpid()
        try:
            self.proc = subprocess.Popen(
                qemu_argv(self.qemu, self.elf, uart0, self.trace.chardev), pass_fds=(uart0,),
                stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                preexec_fn=lambda: _child_setup(parent, libc))
        except OSError as err:
            raise EmulatorError(f"emulate: cannot start {self.qemu}: {err}", code=1) from err
        finally:
            self.relay.guest.close()
        assert self.proc.stdout is not None
        os.set_blocking(self.proc.stdout.fileno(), False)

    def _wait_boot(self) -> None:
        deadline = time.monotonic() + BOOT_TIMEOUT_S
        while self.reader.boot is None:
            if self.signo:
                raise EmulatorError(f"emulate: signal {self.signo} before the firmware booted",
                                    code=128 + self.signo)
            if time.monotonic() > deadline or not self._pump():
                raise EmulatorError(f"emulate: the {qb.TARGET} firmware did not boot under "
                                    f"{self.qemu} ({self._qemu_said()})", code=1)
        assert self.trace is not None
        self.trace.forget_paths()  # QEMU has them open: the firmware wrote its BOOT record
        check_boot(self.reader.boot, self.cfg.wheels, self.cfg.rate_mhz, self.cfg.accel_step_lsb)

    def _banner(self) -> None:
        c, boot, relay = self.cfg, self.reader.boot, self.relay
        assert self.proc is not None and boot is not None and relay is not None
        link = f"pty {c.path} -> {relay.pts}" if relay.pts else f"serial {c.path}"
        print(f"omni_emulator: running on {qb.TARGET} under {os.path.basename(self.qemu)} (pid "
              f"{self.proc.pid}), boot id 0x{boot.boot_id:08x}, {link}, {c.wheels} wheels at "
              f"{c.rate_mhz} mHz, accel step {c.accel_step_lsb} LSB, {c.mode} mode, log "
              f"{c.log_path or 'none'}", file=sys.stderr, flush=True)

    def _stream(self) -> bool:
        """Relays and reads the trace until END; False if QEMU ended first or did not halt."""
        halt_deadline: float | None = None
        while not self.reader.ended:
            if self.signo and halt_deadline is None:
                self._send_halt()
                halt_deadline = time.monotonic() + HALT_TIMEOUT_S
            if halt_deadline is not None and time.monotonic() > halt_deadline:
                print(f"emulate: the firmware did not answer the halt within {HALT_TIMEOUT_S:g} s",
                      file=sys.stderr)
                return False
            if not self._pump():
                print(f"emulate: {self.qemu} ended before the firmware halted "
                      f"({self._qemu_said()})", file=sys.stderr)
                return False
        return True

    def _send_halt(self) -> None:
        assert self.trace is not None
        try:
            self.trace.write(halt_command(0))
        except OSError:
            pass  # QEMU is gone: _pump reports it

    def _pump(self) -> bool:
        """One poll of the relay, QEMU's output and (every TRACE_EVERY_S) the trace port; False
        when QEMU has ended and the trace is drained."""
        assert self.proc is not None and self.proc.stdout is not None
        assert self.relay is not None and self.trace is not None
        now = time.monotonic()
        fds = self.relay.poll_fds(now)
        if self._qemu_out is not None:
            fds.append(self.proc.stdout.fileno())
        if now >= self.trace_at:
            fds.append(self.trace.fd)
        poller = select.poll()
        for fd in fds:
            poller.register(fd, select.POLLIN)
        wake_at = min(now + 0.1, self.trace_at if self.trace_at > now else now + 0.1,
                      self.relay.retry_at if self.relay.retry_at > now else now + 0.1)
        events = dict(poller.poll(1000 * (wake_at - now)))
        now = time.monotonic()
        self.relay.service(events, fds, now)
        if events.get(self.proc.stdout.fileno(), 0):
            self._qemu_output(os.read(self.proc.stdout.fileno(), 65536))
        if self.trace.fd in fds:
            self.trace_at = now + TRACE_EVERY_S
            if events.get(self.trace.fd, 0) and not self._read_trace():
                return False
        return self.proc.poll() is None or bool(events)

    def _read_trace(self) -> bool:
        """The records that came; False when QEMU closed the trace port."""
        assert self.trace is not None
        data = self.trace.read()
        if data is None:
            return False
        rows = self.reader.feed(data)
        if rows:
            self.clock.add(time.monotonic(), rows[-1].tick)
            if self.log is not None:
                self.log.write("".join(row.csv(self.cfg.rate_mhz) for row in rows))
                self.log_rows += len(rows)
        return True

    def _qemu_output(self, data: bytes) -> None:
        """QEMU's output, line by line, to our stderr (its known remarks left out); b"": EOF."""
        if self._qemu_out is None:
            return
        *lines, rest = (self._qemu_out + (data or b"\n")).split(b"\n")
        self._qemu_out = rest if data else None
        for raw in lines:
            line = raw.decode(errors="replace").strip()
            if line and not any(noise in line for noise in QEMU_NOISE):
                print(f"qemu: {line}", file=sys.stderr, flush=True)

    def _qemu_said(self) -> str:
        assert self.proc is not None
        code = self.proc.poll()
        return "still running" if code is None else f"exit status {code}"

    def _report(self) -> None:
        rate = self.clock.rate()
        if rate is not None:
            nominal, wall_s = self.cfg.rate_hz, self.clock.span_s
            print(f"omni_emulator: emulated clock {rate:.2f} ticks/s over {wall_s:.3f} s of wall "
                  f"time (nominal {nominal:g} Hz: {1e6 * (rate / nominal - 1):+.0f} ppm)",
                  file=sys.stderr)
        if self.reader.ended and self.relay is not None:
            print(summary(self.reader.values, self.log_rows, self.reader.gaps, self.relay.stats),
                  file=sys.stderr)

    def _finish_log(self) -> None:
        if self.log is not None and self.tmp_log and self.cfg.log_path:
            self.log.close()
            self.log = None
            os.replace(self.tmp_log, self.cfg.log_path)

    def _stop_qemu(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self._kill()

    def _kill(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()

    def _cleanup(self) -> None:
        """Every way out: QEMU reaped, the pty link and a temporary log removed."""
        self._stop_qemu()
        if self.trace is not None:
            self.trace.close()
        if self.relay is not None:
            self.relay.close()
        if self.log is not None:
            self.log.close()
        if self.tmp_log and os.path.exists(self.tmp_log):
            os.unlink(self.tmp_log)
