"""Output files: checked before anything is computed, written atomically, never over an input.

Every command that writes a file goes through this module (and every input is checked by
:func:`check_input`: a regular file, never a FIFO, a device or a directory):

* :func:`check_output` refuses (``InputError``, exit 2) an output that is one of
  the command's inputs (same file, also through a symlink or a hard link), a
  directory, a device node, a FIFO or a socket, and (``overwrite=False``) an
  existing file.  Commands call it before they plan, so a refusal costs nothing.
* :func:`atomic_output` writes to a temporary file beside the target and renames
  it over the target: a failed or interrupted write leaves no file behind,
  half-written or otherwise.  A write the file system refuses (a full disk, a
  quota, an I/O error) is :class:`OutputError` (exit 1), one line naming the file.  A symlink is written through (its target file is
  replaced, the link kept).  SIGTERM and SIGHUP during the write remove the
  temporary file and end the command with :class:`SignalExit` (exit 128 + n);
  an ignored SIGHUP (``nohup``) stays ignored.  A ``kill -9`` cannot be caught:
  temporary files are named ``.NAME.omnistream-tmp-PID-XXXX`` and the next write
  into the same directory removes those whose process is gone.
"""

from __future__ import annotations

import atexit
import contextlib
import errno
import os
import signal
import stat
import tempfile
import threading
from pathlib import Path
from typing import IO, Iterable, Iterator

from .errors import InputError, OutputError

TEMP_MARK = ".omnistream-tmp-"
CAUGHT_SIGNALS = (signal.SIGTERM, signal.SIGHUP)
FIX_OUTPUT = "give -o a regular file path that is not one of the inputs"

_live_temps: set[str] = set()  # temporary files of this process not yet renamed or removed


class SignalExit(BaseException):
    """A caught SIGTERM/SIGHUP ended the command (exit 128 + signal number)."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        super().__init__(f"interrupted by {signal.Signals(signum).name}")

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


def _kind(mode: int) -> str | None:
    """What a non-regular file is, in words; None for a regular file."""
    for test, name in ((stat.S_ISDIR, "a directory"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return None if stat.S_ISREG(mode) else "not a regular file"


def check_output(path: str | Path, inputs: Iterable[str | Path] = (), *,
                 overwrite: bool = True, option: str = "-o") -> Path:
    """The file that writing ``path`` will replace (symlinks resolved), after the checks.

    Raises :class:`InputError` (naming the path, why and the fix) when ``path``
    is one of ``inputs``, a directory, a device, a FIFO or a socket, when its
    directory does not exist, or when it exists and ``overwrite`` is False.
    """
    text = str(path)
    if not text:
        raise InputError("is empty, not a file name", source=option, fix=FIX_OUTPUT)
    if text == "-":
        raise InputError("'-' (standard output) is not an output here: outputs are files, "
                         "written whole or not at all", source=option,
                         fix="give a file name, e.g. -o out.npz")
    target = Path(os.path.realpath(text))
    try:
        st = os.stat(target)
    except FileNotFoundError:
        st = None
    except OSError as err:
        raise InputError(f"cannot be inspected: {err.strerror}", source=text,
                         fix="check the path and permissions") from err
    if st is not None:
        kind = _kind(st.st_mode)
        if kind is not None:
            raise InputError(f"is {kind}; an output must be a regular file", source=text,
                             fix="give -o a file path (e.g. inside that directory)"
                             if stat.S_ISDIR(st.st_mode) else FIX_OUTPUT)
        for source in inputs:
            if _same_file(st, target, source):
                same = "" if os.path.abspath(str(source)) == os.path.abspath(text) else f" ({source})"
                raise InputError(f"is this command's input{same}; writing it would destroy it",
                                 source=text, fix="write the output to another file name")
        if not overwrite:
            raise InputError("already exists", source=text,
                             fix="pass --force to replace it, or choose another file name")
    elif text.endswith(os.sep):
        raise InputError("names a directory (it ends with a slash); an output must be a file",
                         source=text, fix=FIX_OUTPUT)
    if not target.parent.is_dir():
        raise InputError(f"cannot be written: directory {str(target.parent)!r} does not exist",
                         source=text, fix="create the directory or choose another path")
    return target


def check_input(path: str | Path, what: str, error: type[InputError] = InputError) -> None:
    """An input is read from a regular file: an empty name, or a FIFO (it would block the command
    until a writer came), a device (``/dev/zero`` never ends), a socket or a directory is refused
    (``error``, exit 2), naming it and what ``what`` (e.g. ``"mission"``) should be.  A file that
    is not there, or cannot be opened, is left to the reader, which says why."""
    text = str(path)
    if not text:
        raise error(f"the {what} file name is empty ('')",
                    fix=f"name the {what} file, e.g. {_EXAMPLE_INPUT.get(what, 'mission.toml')}")
    try:
        st = os.stat(text)
    except OSError:
        return
    kind = _kind(st.st_mode)
    if kind is not None:
        raise error(f"is {kind}, not a file; the {what} is read from a regular file", source=text,
                    fix=f"name the {what} file itself, e.g. {_EXAMPLE_INPUT.get(what, 'mission.toml')}")


_EXAMPLE_INPUT = {"mission": "mission.toml", "table": "table.npz",
                  "mission or table": "mission.toml or table.npz", "feedback log": "feedback.csv"}


def _same_file(st: os.stat_result, target: Path, source: str | Path) -> bool:
    try:
        other = os.stat(source)
    except OSError:
        return Path(os.path.realpath(str(source))) == target
    return (other.st_dev, other.st_ino) == (st.st_dev, st.st_ino)


@contextlib.contextmanager
def atomic_output(path: str | Path, mode: str = "wb", *,
                  inputs: Iterable[str | Path] = ()) -> Iterator[IO]:
    """Open a temporary file beside ``path``; on success rename it over ``path``.

    ``path`` is checked with :func:`check_output` first (a symlink is written
    through).  On any exception, SIGTERM or SIGHUP the temporary file is removed
    and ``path`` is untouched.  Raises :class:`InputError` if the file cannot be
    written there.
    """
    target = check_output(path, inputs)
    remove_stale_temps(target)
    with _signals_remove_temps():
        with _signals_held():  # a signal between mkstemp and the try would strand the file
            try:
                fd, tmp = tempfile.mkstemp(prefix=f".{target.name}{TEMP_MARK}{os.getpid()}-",
                                           dir=target.parent)
            except OSError as err:
                if err.errno in WRITE_FAILURES:
                    raise _write_failed(path, err) from err
                raise InputError(f"cannot be written: {err.strerror}", source=str(path),
                                 fix="choose a writable output path") from err
            _live_temps.add(tmp)
        try:
            os.fchmod(fd, _output_mode(target))  # mkstemp makes 0600; an output is an ordinary file
            with (os.fdopen(fd, mode) if "b" in mode
                  else os.fdopen(fd, mode, encoding="utf-8", newline="")) as fh:
                yield fh
                fh.flush()
                os.fsync(fh.fileno())
            with _signals_held():
                os.replace(tmp, target)
                _live_temps.discard(tmp)
        except BaseException as err:
            _remove(tmp)
            if isinstance(err, OSError) and err.errno in WRITE_FAILURES and not _interrupted:
                raise _write_failed(path, err) from err
            if _interrupted and not isinstance(err, (SignalExit, KeyboardInterrupt)):
                # a library's own cleanup failed after the signal (numpy's zip writer raises
                # ValueError closing a half-written member): the signal is why we stop
                signum = _interrupted[-1]
                if signum == signal.SIGINT:
                    raise KeyboardInterrupt from err
                raise SignalExit(signum) from err
            raise


WRITE_FAILURES = {errno.ENOSPC, errno.EDQUOT, errno.EIO, errno.EFBIG}


def _write_failed(path: str | Path, err: OSError) -> OutputError:
    """The one line for a write the file system refused (exit 1; nothing was left behind)."""
    where = Path(path).parent if str(Path(path).parent) else Path(".")
    return OutputError(f"{path}: cannot be written: {err.strerror or err} (nothing was written; "
                       f"fix: free space on the file system of {where}, or write to another place)")


def write_atomic(path: str | Path, data: bytes | str, *, inputs: Iterable[str | Path] = ()) -> None:
    """Write ``data`` (bytes, or text as UTF-8) to ``path`` atomically (see :func:`atomic_output`)."""
    mode = "wb" if isinstance(data, (bytes, bytearray)) else "w"
    with atomic_output(path, mode, inputs=inputs) as fh:
        fh.write(data)


def remove_stale_temps(target: str | Path) -> list[str]:
    """Remove the temporary files in ``target``'s directory left by omnistream processes
    that are gone (a ``kill -9`` mid-write), whatever output they were for; returns the
    names removed.  A live process's temporaries and other files are left alone."""
    directory = Path(target).parent
    removed: list[str] = []
    try:
        names = os.listdir(directory)
    except OSError:
        return removed
    for name in names:
        head, mark, tail = name.partition(TEMP_MARK)
        if not (mark and head.startswith(".")):
            continue
        pid_text = tail.split("-", 1)[0]
        if not pid_text.isdigit() or _alive(int(pid_text)):
            continue
        with contextlib.suppress(OSError):
            os.unlink(directory / name)
            removed.append(name)
    return removed


def _alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, another user's
        return True
    return True


def _remove(tmp: str) -> None:
    with contextlib.suppress(OSError):
        os.unlink(tmp)
    _live_temps.discard(tmp)


@atexit.register
def _remove_all_temps() -> None:
    for tmp in list(_live_temps):
        _remove(tmp)


_interrupted: list[int] = []  # the signals that arrived during a write (see atomic_output)


def _raise_signal_exit(signum: int, _frame: object) -> None:
    _interrupted.append(signum)
    raise SignalExit(signum)


def _raise_keyboard_interrupt(signum: int, _frame: object) -> None:
    _interrupted.append(signum)
    raise KeyboardInterrupt


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """SIGTERM/SIGHUP/SIGINT wait (pending, not lost) until the block is over."""
    held = {signal.SIGINT, *CAUGHT_SIGNALS}
    main = threading.current_thread() is threading.main_thread()
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, held) if main else None
    try:
        yield
    finally:
        if previous is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, previous)


@contextlib.contextmanager
def _signals_remove_temps() -> Iterator[None]:
    """During the block, SIGTERM/SIGHUP raise :class:`SignalExit` (so the write's cleanup
    runs) where they would otherwise kill the process; handlers someone else installed,
    and an ignored signal, are left as they are."""
    installed = {}
    if threading.current_thread() is threading.main_thread():
        for signum in CAUGHT_SIGNALS:
            if signal.getsignal(signum) is signal.SIG_DFL:
                installed[signum] = signal.signal(signum, _raise_signal_exit)
        if signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            installed[signal.SIGINT] = signal.signal(signal.SIGINT, _raise_keyboard_interrupt)
    try:
        yield
    finally:
        for signum, previous in installed.items():
            signal.signal(signum, previous)


def _output_mode(target: Path) -> int:
    """The mode a plain ``open(path, "w")`` would give: the target's own, or 0666 less umask."""
    try:
        return target.stat().st_mode & 0o7777
    except OSError:
        umask = os.umask(0)
        os.umask(umask)
        return 0o666 & ~umask
