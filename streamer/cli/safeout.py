"""Standard output that may go away: ``omnistream plan m.toml -o t.npz | head -2``.

When the reader of stdout closes the pipe, the command's purpose (writing the
table, the dump, the figure) is still worth finishing: :class:`PipeSafeStdout`
drops the rest of stdout instead of raising ``BrokenPipeError`` in the middle
of the command, and the CLI prints one note on stderr at the end.
"""

from __future__ import annotations

import os
import sys
from typing import TextIO


class PipeSafeStdout:
    """A text stream wrapping stdout; after a broken pipe it discards what is written."""

    def __init__(self, stream: TextIO) -> None:
        self._stream = stream
        self.broken = False

    def _break(self) -> None:
        self.broken = True
        # later flushes of the buffered stream (also at interpreter exit) go nowhere
        try:
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._stream.fileno())
            os.close(devnull)
        except (OSError, ValueError):
            pass

    def write(self, text: str) -> int:
        if not self.broken:
            try:
                return self._stream.write(text)
            except BrokenPipeError:
                self._break()
        return len(text)

    def flush(self) -> None:
        if not self.broken:
            try:
                self._stream.flush()
            except BrokenPipeError:
                self._break()

    def __getattr__(self, name: str):  # isatty, fileno, encoding, ...
        return getattr(self._stream, name)


def install() -> PipeSafeStdout:
    """Wrap ``sys.stdout`` (once) and return the wrapper; the caller restores the original."""
    if not isinstance(sys.stdout, PipeSafeStdout):
        sys.stdout = PipeSafeStdout(sys.stdout)
    return sys.stdout
