"""Planning options shared by ``plan``, ``plot`` and ``stream``, their warnings, segment lists.

A mission planned in memory takes the same options as ``plan``; the per-segment listing
choice is that of ``plan`` and ``info``."""

from __future__ import annotations

import argparse
import sys
from typing import Any, Sequence

from ..budget import DEFAULT_MAX_ROWS
from ..errors import InputError

# With more segments than this, plan and info list the worst ones and the totals.
SUMMARY_SEGMENTS = 12
WORST_SEGMENTS = 5


def add_plan_options(p: argparse.ArgumentParser) -> None:
    """--max-rows and --allow-posture-overshoot."""
    p.add_argument("--max-rows", metavar="N",
                   help=f"refuse a table of more rows than this (default {DEFAULT_MAX_ROWS:,}); "
                        "the rows and memory are estimated before anything is sampled")
    p.add_argument("--allow-posture-overshoot", action="store_true",
                   help="plan the paper's posture as published even where it overshoots its "
                        "end values (near a singular T); the overshoot is printed as a warning")


def plan_options(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments of ``build_table`` the options give; raises InputError."""
    text = getattr(args, "max_rows", None)
    max_rows = DEFAULT_MAX_ROWS
    if text is not None:
        try:
            max_rows = int(text)
        except ValueError:
            max_rows = 0
        if max_rows < 2:
            raise InputError(f"must be a whole number of rows >= 2, not {text!r}",
                             source="--max-rows", fix=f"use e.g. --max-rows {DEFAULT_MAX_ROWS * 2}")
    return {"max_rows": max_rows,
            "allow_posture_overshoot": bool(getattr(args, "allow_posture_overshoot", False))}


def warning(line: str) -> None:
    """One warning line on stderr."""
    print(f"omnistream: warning: {line}", file=sys.stderr)


def print_warnings(report: Any) -> None:
    """Each planning warning (an overshooting posture planned on request) on stderr."""
    for line in getattr(report, "posture_warnings", ()):
        warning(line)


def add_segments_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--segments", choices=("summary", "all"), default="summary",
                   help=f"per-segment lines: all of them, or (default) all up to "
                        f"{SUMMARY_SEGMENTS} segments and the {WORST_SEGMENTS} worst beyond")


def pick_segments(count: int, badness: Sequence[float], mode: str) -> list[int] | None:
    """The segment indices to list (in order), or None for all of them."""
    if mode == "all" or count <= SUMMARY_SEGMENTS:
        return None
    worst = sorted(range(count), key=lambda i: badness[i], reverse=True)[:WORST_SEGMENTS]
    return sorted(worst)


def omitted_line(count: int, shown: list[int] | None, what: str) -> list[str]:
    """The line that says how many segments were left out, and how to see them."""
    if shown is None:
        return []
    return [f"  ... {count - len(shown)} of {count} segments not listed (shown: the "
            f"{len(shown)} {what}; --segments all lists every one)"]
