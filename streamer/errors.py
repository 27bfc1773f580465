"""Exception tree of the streamer package (one root, subclassed by phase).

The CLI maps these to exit codes: ``MissionError``, ``PlanningError`` and
``TableError`` are bad input (exit 2); ``TransportError`` and ``DeadlineError``
are runtime failures (exit 1).  Each carries a one-line message that names the
file, the field and the fix, so the CLI can print ``str(err)`` and nothing else.
"""

from __future__ import annotations


class OmnistreamError(Exception):
    """Root of every error this package raises on purpose."""

    exit_code = 1


class InputError(OmnistreamError, ValueError):
    """Bad input from a person: a file, a field or an option (exit 2).

    ``source`` is the file (or option) at fault, ``field`` the key inside it,
    ``fix`` what to do about it.  ``str()`` joins them into one line.
    """

    exit_code = 2

    def __init__(self, message: str, *, source: str | None = None,
                 field: str | None = None, fix: str | None = None) -> None:
        self.message = message
        self.source = source
        self.field = field
        self.fix = fix
        super().__init__(self._one_line())

    def _one_line(self) -> str:
        parts = []
        if self.source:
            parts.append(str(self.source))
        if self.field:
            parts.append(self.field)
        head = ": ".join(parts)
        text = f"{head}: {self.message}" if head else self.message
        if self.fix:
            text = f"{text} (fix: {self.fix})"
        return text.replace("\n", " ")


class MissionError(InputError):
    """The mission file is malformed: syntax, missing/unknown keys, bad values."""


class PlanningError(InputError):
    """The mission is well-formed but cannot be planned (infeasible, singular, overflow)."""


class TableError(InputError):
    """A setpoint table file is unreadable, corrupt (CRC), or of another version/shape."""


class TransportError(OmnistreamError):
    """The bus or port refused a frame, went away, or could not be opened (exit 1)."""


class DeadlineError(OmnistreamError):
    """The deadline policy aborted the stream (too many rows skipped in a row; exit 1)."""
