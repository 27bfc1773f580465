"""Exception tree of the streamer package (one root, subclassed by phase).

The CLI maps these to exit codes: ``MissionError``, ``PlanningError`` and
``TableError`` are bad input (exit 2); ``TransportError``, ``DeadlineError`` and
``OutputError`` (a full disk) are runtime failures (exit 1).  Each carries a one-line message that names the
file, the field and the fix, so the CLI can print it and nothing else (an
option as its flag: :meth:`InputError.render`).
"""

from __future__ import annotations

from typing import Mapping

# The options an error text may name as ``{name}`` (library parameter names; the CLI maps
# each to its flag).
OPTION_NAMES = ("interface", "channel", "bitrate", "serial", "baud", "log", "protocol", "rate",
                "dry_run", "base_id", "mode", "lead_ms", "handshake_ms", "no_handshake",
                "feedback_log", "silence_ms")


class OmnistreamError(Exception):
    """Root of every error this package raises on purpose."""

    exit_code = 1


class InputError(OmnistreamError, ValueError):
    """Bad input from a person: a file, a field or an option (exit 2).

    ``source`` is the file at fault, ``field`` the key inside it, ``fix`` what to
    do about it.  ``option`` is the parameter at fault when no file is (e.g.
    ``"interface"``).  The texts name options as ``{name}`` (``"give {interface}
    socketcan"``): ``str()`` says the bare name, the command line its flag
    (:meth:`render` with the CLI's names).  ``str()`` joins it all into one line.
    """

    exit_code = 2

    def __init__(self, message: str, *, source: str | None = None,
                 field: str | None = None, fix: str | None = None,
                 option: str | None = None) -> None:
        self.message = message
        self.source = source
        self.field = field
        self.fix = fix
        self.option = option
        super().__init__(self.render({}))

    def render(self, names: Mapping[str, str]) -> str:
        """The one line, with each ``{name}`` of an option said as ``names[name]`` (default: name)."""
        parts = []
        if self.source:
            parts.append(str(self.source))
        elif self.option:
            parts.append(f"{{{self.option}}}")
        if self.field:
            parts.append(self.field)
        head = ": ".join(parts)
        text = f"{head}: {self.message}" if head else self.message
        if self.fix:
            text = f"{text} (fix: {self.fix})"
        for name in OPTION_NAMES:
            text = text.replace(f"{{{name}}}", names.get(name, name))
        return text.replace("\n", " ")


class MissionError(InputError):
    """The mission file is malformed: syntax, missing/unknown keys, bad values."""


class PlanningError(InputError):
    """The mission is well-formed but cannot be planned (infeasible, singular, overflow)."""


class ModeRefused(InputError):
    """The firmware does not play the mode the handshake asked for (its answer MODE, nothing
    else differing); ``supported`` is the Mode bits it advertised."""

    supported: int = 0


class TableError(InputError):
    """A setpoint table file is unreadable, corrupt (CRC), or of another version/shape."""


class InternalError(OmnistreamError):
    """A result failed the check it must pass before it is used: a bug, never bad input (exit 1).

    The message says where; the CLI adds a request for a bug report."""

    def __init__(self, message: str) -> None:
        self.message = message
        super().__init__(f"internal error: {message} (please report this bug with the "
                         f"mission file and `omnistream --version`)")


class OutputError(OmnistreamError):
    """An output file could not be written whole: a full disk, a quota, an I/O error (exit 1).
    Nothing is left behind: the temporary file is removed, the target untouched."""


class TransportError(OmnistreamError):
    """The bus or port refused a frame, went away, or could not be opened (exit 1)."""


class DeadlineError(OmnistreamError):
    """The deadline policy aborted the stream (too many rows skipped in a row; exit 1)."""


class FirmwareError(OmnistreamError):
    """The firmware did not answer the handshake, refused it at run time, or its ring ran dry
    (exit 1)."""


class FirmwareRestart(FirmwareError):
    """The firmware restarted mid-stream (a new boot id, its tick counter went back) or another
    session took it (exit 1)."""


class FirmwareSilent(FirmwareError):
    """No STATUS page for three expected periods while streaming (exit 1)."""


class FirmwareTrip(FirmwareError):
    """The firmware's watchdog tripped, or it latched an EMERGENCY stop, during the stream (exit 1)."""
