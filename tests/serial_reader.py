"""The far end of a pty in its own process: decode the native serial byte stream.

Usage: ``python tests/serial_reader.py FD OUT.json [--close-after N]``.  Reads the
pty master ``FD`` (inherited), decodes with ``firmware_protocol.SerialStreamDecoder``
only, and writes every message and error counter to ``OUT.json`` when the
writer goes away (EIO/EOF) or, with ``--close-after N``, after N messages, when
it closes its end on purpose (the streamer must then fail cleanly).
"""

from __future__ import annotations

import argparse
import errno
import json
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from firmware_protocol import SerialSetpoint, SerialStop, SerialStreamDecoder  # noqa: E402

WAIT_FOR_WRITER_S = 60.0


def read_chunks(fd: int, close_after: int | None, decoder: SerialStreamDecoder, report: dict) -> None:
    started, seen_data = time.monotonic(), False
    while True:
        try:
            chunk = os.read(fd, 65536)
        except OSError as err:
            if err.errno != errno.EIO:
                raise
            chunk = b""
        if not chunk:
            # EIO before the writer opened the slave side is not the end
            if seen_data or time.monotonic() - started > WAIT_FOR_WRITER_S:
                return
            time.sleep(0.01)
            continue
        seen_data = True
        for msg in decoder.feed(chunk):
            if isinstance(msg, SerialSetpoint):
                report["setpoints"].append([msg.seq, int(msg.flags), list(msg.wheel_lsb)])
            elif isinstance(msg, SerialStop):
                report["stops"].append([msg.seq, int(msg.reason)])
            if close_after is not None and len(report["setpoints"]) >= close_after:
                return


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("fd", type=int)
    parser.add_argument("out")
    parser.add_argument("--close-after", type=int)
    args = parser.parse_args()
    decoder = SerialStreamDecoder()
    report: dict = {"setpoints": [], "stops": []}
    try:
        read_chunks(args.fd, args.close_after, decoder, report)
    finally:
        os.close(args.fd)
        report["errors"] = decoder.errors.as_dict()
        report["frames"] = decoder.frames
        Path(args.out).write_text(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
