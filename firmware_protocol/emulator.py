"""``python -m firmware_protocol emulate``: the C receiver run as a firmware on this machine.

The C reference (``c/omni_receiver.h``) is linked with ``c/omni_emulator.c`` by the system C
compiler (``$CC``, else ``cc``), once per source and compiler version: the binary is cached under
``$XDG_CACHE_HOME/omnistream/emulator/<hash>/`` (default ``~/.cache``), the hash covering every file
of ``c/``, the compiler's path and ``--version`` text and the flags.  The emulator then replaces
this Python process (``exec``): it is a process of its own with its own clock (``--clock-ppm``
detunes it), a boot id drawn at each start, it gets the signals
directly, and its exit status is the command's (0 after ``--duration``, 128 + the signal after
SIGINT/SIGTERM/SIGHUP/SIGQUIT, 1 on a link error).  Bad arguments, a missing port or CAN interface
or no C compiler exit 2 here, before anything runs.  ``--pty PATH`` needs no other program: the
emulator opens a pty itself, links PATH to the end the host opens, and removes PATH at the end.
``--baud`` paces a serial link or pty (baud / 10 bytes a second each way); ``--mode segments``
offers live, buffered and segments playback (the receiver built with 16-piece rings).  There is no
motor: each output goes through the motor model of :mod:`firmware_protocol.motor`
(``--motor-lag-ms``, ``--wheel-scale``, ``--feedback-noise``, ``--feedback-seed``) and is reported in
FEEDBACK ``--feedback-hz`` times a second (default 100; 0: none).
"""

from __future__ import annotations

import argparse
import hashlib
import math
import os
import shutil
import stat
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from .definition import DEFAULT_BASE_ID, DEFAULT_SCALE_RADPS_PER_LSB, DEFAULT_SERIAL_BAUD, MAX_BASE_ID
from .errors import ProtocolError
from .motor import MotorModel, add_motor_arguments, given_motor_options, model_from_args

CFLAGS = ("-std=gnu11", "-O2", "-Wall", "-Wextra", "-pthread")
LDLIBS = ("-lm",)  # the motor model's exp, log, sqrt, cos
SOURCE = "omni_emulator.c"
BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 921600, 1000000, 2000000,
         3000000, 4000000)
DEFAULT_ACCEL_RADPS2 = 400.0  # the accel step default: this wheel acceleration at --rate and --scale
MAX_CLOCK_PPM = 100_000.0  # --clock-ppm: a clock error up to 10 % either way
MIN_BAUD = 300  # --baud on a pty: the pace only (a pty has no termios rate)


class EmulatorError(ProtocolError):
    """The emulator cannot be built or started; ``code`` is the exit status (2 bad input, 1 other)."""

    def __init__(self, message: str, code: int = 2) -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class EmulatorConfig:
    """What the emulated firmware is built for; ``link`` is ``can``, ``serial`` or ``pty`` (a pty
    of its own, its other end linked at ``path``)."""

    link: str
    path: str                  # CAN interface name, serial device path, or the pty link to make
    wheels: int
    rate_hz: float = 1000.0
    accel_step_lsb: int = 40
    scale_radps_per_lsb: float = DEFAULT_SCALE_RADPS_PER_LSB
    mode: str = "live"
    baud: int = DEFAULT_SERIAL_BAUD
    base_id: int = DEFAULT_BASE_ID
    duration_s: float | None = None
    log_path: str | None = None
    clock_ppm: float = 0.0     # the tick period is (1 + clock_ppm / 1e6) x nominal; the nominal rate is reported
    motor: MotorModel = MotorModel()  # what FEEDBACK reports (the default: no lag, 100 Hz)
    motor_options: tuple[str, ...] = ()  # the motor options given (a target without the model refuses them)

    @property
    def rate_mhz(self) -> int:
        return round(self.rate_hz * 1000.0)

    def argv(self, binary: Path) -> list[str]:
        """The emulator's command line."""
        args = [str(binary), "--link", self.link, "--path", self.path, "--baud", str(self.baud),
                "--wheels", str(self.wheels), "--rate-mhz", str(self.rate_mhz),
                "--accel-step", str(self.accel_step_lsb), "--scale", repr(self.scale_radps_per_lsb),
                "--base-id", str(self.base_id), "--mode", self.mode]
        if self.duration_s is not None:
            args += ["--ticks", str(max(1, round(self.duration_s * self.rate_hz)))]
        if self.log_path is not None:
            args += ["--log", self.log_path]
        if self.clock_ppm:
            args += ["--clock-ppm", repr(float(self.clock_ppm))]
        return args + self._motor_argv()

    def _motor_argv(self) -> list[str]:
        m = self.motor
        args = ["--feedback-mhz", str(round(m.feedback_hz * 1000.0))]
        if m.lag_s:
            args += ["--motor-lag-ms", repr(m.lag_s * 1e3)]
        for wheel, scale in m.wheel_scale:
            args += ["--wheel-scale", f"{wheel}={scale!r}"]
        if m.noise_radps:
            args += ["--feedback-noise-lsb", repr(m.noise_radps / self.scale_radps_per_lsb),
                     "--feedback-seed", str(m.seed)]
        return args


# --------------------------------------------------------------------------- build cache


def _sources() -> dict[str, bytes]:
    c_dir = resources.files(__package__).joinpath("c")
    return {entry.name: entry.read_bytes() for entry in sorted(c_dir.iterdir(), key=lambda e: e.name)
            if entry.name.endswith((".h", ".c"))}


def compiler() -> str:
    """The C compiler to use (``$CC`` or ``cc``), or :class:`EmulatorError` (exit 2) if none."""
    name = os.environ.get("CC", "cc")
    path = shutil.which(name)
    if path is None:
        raise EmulatorError(f"emulate: no C compiler ({name!r} not found): install one "
                            f"(apt install gcc) or set CC to its path")
    return path


def build_key(cc: str, sources: dict[str, bytes]) -> str:
    """Hash of the sources, the compiler (path and version text) and the flags."""
    try:
        version = subprocess.run([cc, "--version"], capture_output=True, text=True, timeout=60).stdout
    except OSError as err:
        raise EmulatorError(f"emulate: cannot run the C compiler {cc}: {err}") from err
    digest = hashlib.sha256()
    for part in (os.path.realpath(cc), version, " ".join(CFLAGS + LDLIBS)):
        digest.update(part.encode() + b"\0")
    for name, data in sources.items():
        digest.update(name.encode() + b"\0" + hashlib.sha256(data).digest())
    return digest.hexdigest()[:32]


def cache_dir() -> Path:
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "omnistream" / "emulator"


def build(cc: str | None = None) -> Path:
    """The emulator binary, compiled now or found in the cache; raises :class:`EmulatorError`."""
    cc = cc or compiler()
    sources = _sources()
    target = cache_dir() / build_key(cc, sources) / "omni_emulator"
    if target.is_file() and os.access(target, os.X_OK):
        return target
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent) as tmp:
        for name, data in sources.items():
            (Path(tmp) / name).write_bytes(data)
        exe = Path(tmp) / "omni_emulator"
        proc = subprocess.run([cc, *CFLAGS, "-I", tmp, str(Path(tmp) / SOURCE), "-o", str(exe),
                               *LDLIBS],
                              capture_output=True, text=True, timeout=300)
        if proc.returncode != 0:
            first = (proc.stderr.strip().splitlines() or ["no message"])[0]
            raise EmulatorError(f"emulate: the C compiler {cc} failed on {SOURCE}: {first}", code=1)
        os.replace(exe, target)  # atomic: a concurrent build of the same key is harmless
    return target


# --------------------------------------------------------------------------- checks and start


_EXAMPLE = {"serial": "/dev/ttyACM0", "can": "vcan0", "pty": "/tmp/fw"}


def check_config(cfg: EmulatorConfig) -> None:
    """Bad input (:class:`EmulatorError`, exit 2) before anything is built or opened."""
    if not cfg.path or "/" in cfg.path and cfg.link == "can":
        what = {"serial": "device", "can": "network interface", "pty": "file"}[cfg.link]
        raise EmulatorError(f"emulate: --{cfg.link} {cfg.path!r}: is not a {what} name "
                            f"(fix: name one, e.g. --{cfg.link} {_EXAMPLE[cfg.link]})")
    if cfg.link == "pty":
        _check_pty_link(cfg.path)
    elif cfg.link == "serial":
        if not os.path.exists(cfg.path):
            raise EmulatorError(f"emulate: {cfg.path}: --serial: no such port (fix: name an "
                                f"existing device, or let the emulator make a pty: "
                                f"--pty /tmp/fw, then stream to --serial /tmp/fw)")
        if not stat.S_ISCHR(os.stat(cfg.path).st_mode):
            raise EmulatorError(f"emulate: {cfg.path}: --serial: is a "
                                f"{'directory' if os.path.isdir(cfg.path) else 'file'}, not a serial "
                                "device (fix: name the port, e.g. /dev/ttyACM0, or a pty)")
        if cfg.baud not in BAUDS:
            raise EmulatorError(f"emulate: --baud {cfg.baud}: not a termios rate (fix: use one of "
                                f"{', '.join(map(str, BAUDS))})")
    elif not os.path.exists(f"/sys/class/net/{cfg.path}"):
        raise EmulatorError(f"emulate: --can {cfg.path}: no such network interface (fix: create it "
                            f"with sudo ip link add dev {cfg.path} type vcan && sudo ip link set up "
                            f"{cfg.path}, or name another)")
    if cfg.link != "can" and not MIN_BAUD <= cfg.baud <= BAUDS[-1]:
        raise EmulatorError(f"emulate: --baud {cfg.baud}: must be {MIN_BAUD}..{BAUDS[-1]} (fix: use e.g. 115200)")
    if not 1 <= cfg.accel_step_lsb <= 0xFFFF:
        raise EmulatorError(f"emulate: --accel-step {cfg.accel_step_lsb}: must be 1..65535 LSB (fix: use e.g. 40)")
    if not 0 < cfg.rate_mhz <= 0xFFFFFFFF or cfg.rate_hz > 100_000:
        raise EmulatorError(f"emulate: --rate {cfg.rate_hz:g}: must be > 0 and <= 100000 Hz (fix: use e.g. 1000)")
    if not (math.isfinite(cfg.clock_ppm) and abs(cfg.clock_ppm) <= MAX_CLOCK_PPM):
        raise EmulatorError(f"emulate: --clock-ppm {cfg.clock_ppm:g}: must be -{MAX_CLOCK_PPM:g}..{MAX_CLOCK_PPM:g} "
                            "ppm (fix: use e.g. 20000 for a clock 2 % slow, -20000 for 2 % fast)")
    if not 0 <= cfg.base_id <= MAX_BASE_ID:
        raise EmulatorError(f"emulate: --base-id 0x{cfg.base_id:x}: must be 0..0x{MAX_BASE_ID:x} (fix: use e.g. 0x100)")
    if cfg.log_path is not None:
        _check_output(cfg.log_path, cfg.path)
    problem = cfg.motor.problem(cfg.wheels)
    if problem is not None:
        raise EmulatorError(f"emulate: {problem[0]}: {problem[1]} (fix: {problem[2]})")
    if cfg.motor.feedback_hz > cfg.rate_hz:
        raise EmulatorError(f"emulate: --feedback-hz {cfg.motor.feedback_hz:g}: above the tick rate "
                            f"{cfg.rate_hz:g} Hz; FEEDBACK goes out on a tick (fix: at most "
                            f"--feedback-hz {cfg.rate_hz:g})")


def _check_pty_link(path: str) -> None:
    """``--pty PATH``: a new name in a writable directory, or the stale link of an emulator that
    was killed (a symlink into /dev/pts/, replaced); anything else there is refused."""
    where = f"emulate: --pty {path}"
    if os.path.lexists(path) and not (os.path.islink(path)
                                      and os.readlink(path).startswith("/dev/pts/")):
        raise EmulatorError(f"{where}: already exists; the emulator makes this link to its pty "
                            f"itself (fix: name a path that does not exist, e.g. /tmp/fw)")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent) or not os.access(parent, os.W_OK | os.X_OK):
        raise EmulatorError(f"{where}: {parent} is not a writable directory (fix: create it or "
                            f"name another place, e.g. /tmp/fw)")


def _check_output(path: str, link_path: str) -> None:
    where = f"emulate: --log {path}"
    if os.path.abspath(path) == os.path.abspath(link_path):
        raise EmulatorError(f"{where}: is the link itself (fix: name another file)")
    if os.path.exists(path):
        mode = os.stat(path).st_mode
        if not stat.S_ISREG(mode):
            raise EmulatorError(f"{where}: is a directory, device or FIFO (fix: name a regular file)")
        if os.path.exists(link_path) and os.path.samefile(path, link_path):
            raise EmulatorError(f"{where}: is the link itself (fix: name another file)")
    parent = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(parent) or not os.access(parent, os.W_OK):
        raise EmulatorError(f"{where}: {parent} is not a writable directory (fix: create it or name "
                            f"another place)")


def run(cfg: EmulatorConfig) -> int:
    """Check, build, then become the emulator (``exec``); returns only on an error (raised)."""
    check_config(cfg)
    binary = build()
    sys.stdout.flush()
    sys.stderr.flush()
    os.execv(binary, cfg.argv(binary))
    return 1  # not reached


def add_arguments(parser: argparse.ArgumentParser, positive, wheel_count) -> None:
    """The ``emulate`` options (``positive``/``wheel_count``: argparse types of ``__main__``)."""
    link = parser.add_mutually_exclusive_group(required=True)
    link.add_argument("--can", metavar="CHANNEL", help="SocketCAN interface (vcan0, can0)")
    link.add_argument("--serial", metavar="PATH", help="serial device or pty")
    link.add_argument("--pty", metavar="PATH",
                      help="open a pty and link PATH to its other end, for the host to open "
                           "(`omnistream stream ... --serial PATH`); PATH is removed at the end")
    parser.add_argument("--target", choices=("host", "lm3s6965evb"), default="host",
                        help="host: a process on this machine (default); lm3s6965evb: ARM firmware "
                             "under qemu-system-arm (FIRMWARE.md)")
    parser.add_argument("--baud", type=int, default=DEFAULT_SERIAL_BAUD, metavar="N",
                        help=f"serial baud rate (default {DEFAULT_SERIAL_BAUD}); the emulator moves at "
                             "most N/10 bytes a second each way, a pty included")
    parser.add_argument("--wheels", type=wheel_count, required=True, metavar="N",
                        help="wheel count (1..8)")
    parser.add_argument("--rate", type=positive, default=1000.0, metavar="HZ",
                        help="firmware tick rate, Hz (default 1000)")
    parser.add_argument("--scale", type=positive, default=DEFAULT_SCALE_RADPS_PER_LSB, metavar="S",
                        help="rad/s per LSB (default %(default)s)")
    parser.add_argument("--accel-step", type=int, default=None, metavar="LSB",
                        help=f"max output change per tick (default: {DEFAULT_ACCEL_RADPS2:g} "
                             f"rad/s^2 at --rate and --scale)")
    parser.add_argument("--mode", choices=("live", "buffered", "segments"), default="live",
                        help="live: a v1 firmware (live only, the default); buffered: it also "
                             "plays buffered tables; segments: live, buffered and polynomial "
                             "segments (the host's CONFIG selects)")
    parser.add_argument("--base-id", type=_base_id, default=DEFAULT_BASE_ID, metavar="ID",
                        help="CAN id block base (default 0x100)")
    parser.add_argument("--log", metavar="FILE.csv", help="one row per tick: t_ns,state,seq,w0,...")
    parser.add_argument("--duration", type=positive, metavar="S", help="stop after S seconds")
    parser.add_argument("--clock-ppm", type=float, default=0.0, metavar="P",
                        help="the firmware's clock error: its tick runs (1 + P/1e6) times the nominal "
                             "period while it reports the nominal rate (default 0)")
    add_motor_arguments(parser, "motor model (what FEEDBACK reports; the host target only)")


def _base_id(text: str) -> int:
    try:
        return int(text, 0)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer (e.g. 0x100)") from err


def config_from_args(args: argparse.Namespace) -> EmulatorConfig:
    if not 1e-6 <= args.scale <= 10.0:  # as a mission's [stream] scale; 1e-300 overflowed the step
        raise EmulatorError(f"emulate: --scale {args.scale:g}: must be 1e-6..10 rad/s per LSB (fix: "
                            "use the table's scale, default 0.01)")
    step = args.accel_step
    if step is None:
        step = max(1, math.floor(DEFAULT_ACCEL_RADPS2 / args.rate / args.scale))
    link = "can" if args.can is not None else "pty" if args.pty is not None else "serial"
    return EmulatorConfig(link=link, path=getattr(args, link),
                          wheels=args.wheels, rate_hz=args.rate, accel_step_lsb=step,
                          scale_radps_per_lsb=args.scale, mode=args.mode, baud=args.baud,
                          base_id=args.base_id, duration_s=args.duration, log_path=args.log,
                          clock_ppm=args.clock_ppm, motor=model_from_args(args),
                          motor_options=tuple(given_motor_options(args)))
