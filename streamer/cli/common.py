"""What the command modules share: the error line, flag names for library errors, --rate, limits.

Command modules (``cmd_<name>``) import from here and never from each other.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import Mapping

from ..errors import InputError
from ..limits import LimitCheck, Peak
from ..mission import MAX_RATE_HZ, MIN_RATE_HZ

# The library names an option by its parameter name (``InputError(option=...)`` and ``{name}``
# in its texts); on the command line it is this flag.
FLAGS: Mapping[str, str] = {
    "interface": "--interface", "channel": "--channel", "bitrate": "--bitrate",
    "serial": "--serial", "baud": "--baud", "log": "--log", "protocol": "--protocol",
    "rate": "--rate", "dry_run": "--dry-run", "base_id": "--base-id", "mode": "--mode",
    "lead_ms": "--lead-ms", "handshake_ms": "--handshake-ms", "no_handshake": "--no-handshake",
    "feedback_log": "--feedback-log", "silence_ms": "--silence-ms",
}


def error(message: str) -> None:
    """Print one line on stderr, prefixed with the program name."""
    print(f"omnistream: error: {message}", file=sys.stderr)


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line with a fix (exit 2), not the usage block."""

    def error(self, message: str):  # type: ignore[override,unused-ignore]
        self.exit(2, f"{self.prog}: error: {message} (fix: `{self.prog} --help` lists the "
                     "arguments)\n")


def check_suffix(output: str, suffixes: tuple[str, ...], writes: str, other: str = "") -> None:
    """The name of an output says its format: an ``-o`` whose suffix is none of ``suffixes`` (or
    that has none) is refused before anything is computed (``plan -o table.csv`` would put an .npz
    archive under a name that says CSV).  ``writes`` says what the command writes; ``other``, a
    second way out (another --format)."""
    path = Path(output)
    if path.suffix.lower() in suffixes:
        return
    said = (f"a name ending in {path.suffix} says otherwise" if path.suffix
            else "a name without a suffix does not say so")
    raise InputError(f"{writes}, and {said}", source=output, field="-o",
                     fix=f"name it {path.stem or 'out'}{suffixes[0]}{other}")


def error_text(err: BaseException) -> str:
    """An error's one line as the command line says it: options named by their flags."""
    return err.render(FLAGS) if isinstance(err, InputError) else str(err)


def parse_rate(text: str | None, default_hz: float) -> float:
    """The --rate option in Hz; raises :class:`InputError` unless 1 Hz <= rate <= 20 kHz."""
    if text is None:
        return default_hz
    try:
        rate_hz = float(text)
    except ValueError as err:
        raise InputError(f"must be a number of Hz, not {text!r}", source="--rate",
                         fix="use a rate such as 1000") from err
    if not (math.isfinite(rate_hz) and MIN_RATE_HZ <= rate_hz <= MAX_RATE_HZ):
        raise InputError(f"must be in {MIN_RATE_HZ:g}..{MAX_RATE_HZ:g} Hz, not {text} (below "
                         f"{MIN_RATE_HZ:g} Hz the rows are more than a second apart)",
                         source="--rate", fix="use a rate such as 1000") from None
    return rate_hz



def peak_line(name: str, p: Peak, limit: float, unit: str) -> str:
    """A peak against its limit, with where it happens and the verdict."""
    verdict = "ok" if p.value <= limit else f"EXCEEDS by {p.value / limit:.3f}x"
    return (f"{name:<11}peak {p.value:.3f} {unit} (w{p.wheel} at t = {p.t_s:.3f} s), "
            f"limit {limit:g} {unit}: {verdict}")



def limit_lines(check: LimitCheck) -> list[str]:
    """Peak wheel speed and acceleration against the limits, then each violation."""
    lines = [peak_line("speed", check.peak_speed, check.max_wheel_speed_radps, "rad/s"),
             peak_line("accel", check.peak_accel, check.max_wheel_accel_radps2, "rad/s^2")]
    lines += [f"  violation: {v.describe()}" for v in check.violations]
    return lines
