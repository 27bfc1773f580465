"""The ``omnistream`` command: argument parsing and messages for people, no logic.

Each sub-command lives in its own module ``streamer.cli.cmd_<name>`` with
``register(subparsers)``, which adds its parser and sets ``func`` to a function
``args -> int``.  Errors from the library (``OmnistreamError``) become one line
on stderr and their exit code; Ctrl-C becomes exit 130.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from typing import Sequence

from .. import __version__
from ..errors import OmnistreamError
from ..fileio import SignalExit
from . import safeout
from .common import OneLineParser, error, error_text

# Order is the order of ``omnistream --help``.
COMMAND_MODULES = ("plan", "export", "info", "stream", "demo", "plot", "examples")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="omnistream",
        description="Plan omni-base trajectories (paper: Bezier path, sinusoidal speed, "
                    "trigonometric+polynomial posture) and stream wheel setpoints at a fixed rate.")
    parser.add_argument("--version", action="version", version=f"omnistream {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(f"{__name__}.cmd_{name}").register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    previous = sys.stdout
    stdout = safeout.install()
    try:
        return _run(argv, stdout)
    finally:
        sys.stdout = previous


def _run(argv: Sequence[str] | None, stdout: safeout.PipeSafeStdout) -> int:
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if extra:  # said by the command's own parser, so its --help is the one named
        command = parser._subparsers._group_actions[0].choices[args.command]  # type: ignore[union-attr,index]
        command.error(f"unrecognized arguments: {' '.join(extra)}")
    try:
        code = int(args.func(args) or 0)
    except OmnistreamError as err:
        error(error_text(err))
        return err.exit_code
    except KeyboardInterrupt:
        error("interrupted")
        return 130
    except SignalExit as sig:
        error(f"{sig} (no partial output file is left)")
        return sig.exit_code
    if stdout.broken:
        print("omnistream: note: standard output was closed early (broken pipe); the rest of "
              "the report was dropped, the command itself completed", file=sys.stderr)
    return code
