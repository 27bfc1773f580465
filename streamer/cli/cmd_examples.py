"""``omnistream examples [NAME -o FILE]``: list or copy out the shipped example missions."""

from __future__ import annotations

import argparse

from .. import examples
from ..errors import InputError
from ..fileio import check_output, write_atomic


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("examples", help="list the shipped example missions, or copy one out",
                       description="List the example missions (the paper's cases), or copy one out.")
    p.add_argument("name", nargs="?", help="example name (see the list)")
    p.add_argument("-o", "--output", help="file to write (default: NAME.toml)")
    p.add_argument("--force", action="store_true", help="replace the file if it exists")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    if args.name is None:
        for name in examples.names():
            print(f"{name:<10} {examples.summary(name)}")
        return 0
    if args.name not in examples.names():
        raise InputError(f"no example named {args.name!r}", source="examples", field="NAME",
                         fix="use one of " + ", ".join(examples.names()))
    out = args.output or f"{args.name}.toml"
    check_output(out, overwrite=args.force)
    write_atomic(out, examples.read_bytes(args.name))
    print(f"wrote {out}")
    return 0
