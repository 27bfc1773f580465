"""Time to first frame and frames memory, for tools/bench_planner.py.

* :func:`first_frame`: a mission file to its first frame handed to a bus, in this
  process (interpreter start and imports excluded): parse the TOML, plan, IK, limit
  check (``session.load_source``, as ``omnistream stream`` does), the native adapter
  on a CAN transport, open python-can's ``virtual`` bus, the ``Streamer`` (it encodes
  every frame of the table, the end-of-table ramp and the STOP ticks), then
  ``run()`` up to the moment the first tick reaches the transport's send hook (which
  includes the loop's garbage collection and its first deadline, one period after the
  start).  The stream is stopped right after that first frame.
* :func:`frames_memory`: what the table's frames hold once built, by tracemalloc
  (numpy's buffers included), as one array of raw ``struct can_frame`` records (the
  adapter's ticks) and, as the baseline in the same run, as one ``can.Message`` per
  frame (how the frames were held before).
"""

from __future__ import annotations

import gc
import time
import tracemalloc
import uuid
from pathlib import Path
from typing import Any, Callable

import numpy as np

import firmware_protocol as fp
from streamer.loop import Streamer
from streamer.protocols.native import NativeAdapter
from streamer.session import load_source
from streamer.transport import CanTransport


class _FirstFrame(CanTransport):
    """python-can's virtual bus that notes when the first tick arrives, then asks for a stop."""

    first_ns: int | None = None
    streamer: Streamer | None = None

    def _send_tick(self, frames: Any) -> None:
        if self.first_ns is None:
            super()._send_tick(frames)
            self.first_ns = time.perf_counter_ns()
            if self.streamer is not None:
                self.streamer.request_stop()
            return
        super()._send_tick(frames)


STAGES = ("load_s", "open_s", "encode_s", "loop_s")


def first_frame(path: str | Path, rate_hz: float | None = None) -> dict[str, Any]:
    """From reading ``path`` to the first frame sent on a virtual bus: ``first_frame_s``, the
    table's ``rows`` and the stages (parse + plan + IK + limits, open the bus, the Streamer's
    encoding, the loop up to its first send)."""
    gc.collect()  # the previous run's garbage is not this run's work
    stamps = [time.perf_counter_ns()]
    table, stream = load_source(str(path), rate_hz=rate_hz, protocol="native", base_id=None)
    stamps.append(time.perf_counter_ns())
    adapter = NativeAdapter(table, "can", stream)
    transport = _FirstFrame(interface="virtual", channel=f"bench-first-frame-{uuid.uuid4().hex[:8]}")
    with transport:
        stamps.append(time.perf_counter_ns())
        streamer = Streamer(transport, adapter, rate_hz=table.rate_hz,
                            max_wheel_accel_radps2=table.robot.max_wheel_accel_radps2)
        stamps.append(time.perf_counter_ns())
        transport.streamer = streamer
        result = streamer.run()
    if transport.first_ns is None or result.error is not None:
        raise SystemExit(f"bench_planner: the first-frame stream failed: {result.error}")
    stamps.append(transport.first_ns)
    out: dict[str, Any] = {"rows": int(table.rows), "first_frame_s": (stamps[-1] - stamps[0]) * 1e-9}
    out.update({name: (b - a) * 1e-9 for name, a, b in zip(STAGES, stamps, stamps[1:])})
    return out


def message_ticks(table: Any) -> list[tuple[Any, ...]]:
    """The baseline: every frame of the table as a ``can.Message`` (one object per frame)."""
    import can
    flags = np.full(table.rows, int(fp.Flag.ENABLE), dtype=np.uint8)
    flags[-1] |= int(fp.Flag.LAST)
    frames = fp.encode_can_ticks(table.payload_lsb(), 0, flags, base_id=table.stream.base_id)
    data = frames.data
    ids, dlcs = frames.arbitration_ids, frames.dlcs
    return [tuple(can.Message(arbitration_id=ids[j], data=data[r, j, :dlcs[j]].tobytes(),
                              is_extended_id=False, check=False) for j in range(len(ids)))
            for r in range(table.rows)]


def record_ticks(table: Any) -> Any:
    """The adapter's ticks: one array of raw ``struct can_frame`` records."""
    return NativeAdapter(table, "can", table.stream).table_ticks()


def held_bytes(build: Callable[[], Any]) -> tuple[int, int, float]:
    """(bytes still allocated while the result is held, peak while building, build seconds)."""
    gc.collect()
    tracemalloc.start()
    try:
        t0_ns = time.perf_counter_ns()
        result = build()
        seconds = (time.perf_counter_ns() - t0_ns) * 1e-9
        held, peak = tracemalloc.get_traced_memory()
        del result
    finally:
        tracemalloc.stop()
    return held, peak, seconds


def frames_memory(table: Any, with_messages: bool) -> dict[str, Any]:
    """Frames memory of ``table``: raw records, and ``can.Message`` objects if ``with_messages``."""
    held, peak, _ = held_bytes(lambda: record_ticks(table))
    out: dict[str, Any] = {"frames_bytes": held, "frames_peak_bytes": peak,
                           "messages_bytes": None}
    if with_messages:
        out["messages_bytes"], _, _ = held_bytes(lambda: message_ticks(table))
    return out
