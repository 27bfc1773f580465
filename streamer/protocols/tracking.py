"""Tracking error read back from the controllers (``listen = true``; odrive and vesc today).

The protocols that read back are those whose registry entry names a decoder
(``feedback``).  A second python-can bus on the same channel (its own socket, so the stream's
sender is untouched) hears both our commands (SocketCAN and the ``virtual``
interface deliver one socket's frames to the others) and what the controllers
report: ODrive Get_Encoder_Estimates and Heartbeat, VESC CAN_PACKET_STATUS.
The receive thread only appends raw frames; everything is decoded after the
stream.  Each feedback sample is compared with the last command sent to that
controller before it, both as rad/s at the wheel, on the frames' own
timestamps (one clock).  The loop itself is not involved.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from ..errors import TransportError
from ..protocolconf import protocol_config, protocol_entry


class Listening(Protocol):
    """What the monitor reads frames with: the decoder the protocol's registry entry gives
    (``feedback``; today the OdriveAdapter and VescAdapter themselves)."""

    def decode_command(self, msg: Any) -> tuple[int, float] | None: ...
    def decode_feedback(self, msg: Any) -> tuple[int, float] | None: ...
    def decode_status(self, msg: Any) -> tuple[int, str] | None: ...


@dataclass(frozen=True)
class TrackingReport:
    """Per wheel: feedback samples, RMS and max |feedback - command| in rad/s at the wheel."""

    samples: tuple[int, ...]
    rms_radps: tuple[float, ...]
    max_radps: tuple[float, ...]
    faults: tuple[str, ...]  # controller reports that are not "running fine", first per wheel

    def lines(self) -> list[str]:
        """The tracking part of the end-of-stream report."""
        if not any(self.samples):
            return ["tracking       no feedback received (is the controllers' feedback enabled?)"]
        per_wheel = ", ".join(f"w{i} {rms:.3f}/{peak:.3f}" for i, (rms, peak)
                              in enumerate(zip(self.rms_radps, self.max_radps)))
        lines = [f"tracking       rms/max rad/s at the wheel: {per_wheel} "
                 f"({sum(self.samples)} feedback samples)"]
        lines += [f"controller     {fault}" for fault in self.faults]
        return lines


def monitor_for(adapter: Any, stream: Any, interface: str | None,
                channel: str | None) -> "TrackingMonitor | None":
    """A started monitor when ``[stream.<protocol>] listen = true`` and the protocol's registry
    entry has a read-back decoder (``feedback``), else None.

    Raises :class:`TransportError` if its bus cannot be opened.
    """
    entry = protocol_entry(adapter.name)
    config = protocol_config(adapter.name, stream.config)
    if entry.feedback is None or not getattr(config, "listen", False):
        return None
    bus_kwargs = {k: v for k, v in (("interface", interface), ("channel", channel)) if v}
    return TrackingMonitor(entry.feedback_decoder(adapter), adapter.table.n_wheels, **bus_kwargs)


class TrackingMonitor:
    """Records the frames of one stream on its own bus, then compares feedback with commands."""

    def __init__(self, adapter: Listening, n_wheels: int, **bus_kwargs: Any) -> None:
        import can
        self._adapter, self._n = adapter, n_wheels
        try:
            self._bus = can.Bus(**bus_kwargs)
        except Exception as err:  # python-can raises many kinds for a missing interface
            raise TransportError(f"listen = true: cannot open a second bus to read the "
                                 f"controllers back: {err}") from err
        self._frames: list[Any] = []
        self._report: TrackingReport | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="tracking-monitor", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        recv, keep = self._bus.recv, self._frames.append
        while not self._stop.is_set():
            msg = recv(0.05)
            if msg is not None:
                keep(msg)

    def __enter__(self) -> "TrackingMonitor":
        return self

    def __exit__(self, *exc: object) -> None:
        self.finish()

    def finish(self) -> TrackingReport:
        """Stop listening (after draining what is queued) and compute the report (once: later
        calls return it)."""
        if self._report is not None:
            return self._report
        self._stop.set()
        self._thread.join()
        while (msg := self._bus.recv(0.0)) is not None:
            self._frames.append(msg)
        self._bus.shutdown()
        self._report = tracking_report(self._adapter, self._n, self._frames)
        return self._report


def tracking_report(adapter: Listening, n_wheels: int, frames: list[Any]) -> TrackingReport:
    """Each feedback sample against the last command before it (frames in arrival order)."""
    last_command: list[float | None] = [None] * n_wheels
    errors: list[list[float]] = [[] for _ in range(n_wheels)]
    faults: dict[int, str] = {}
    for msg in frames:
        if (command := adapter.decode_command(msg)) is not None:
            last_command[command[0]] = command[1]
        elif (feedback := adapter.decode_feedback(msg)) is not None:
            wheel, value = feedback
            commanded = last_command[wheel]
            if commanded is not None:
                errors[wheel].append(value - commanded)
        elif (status := adapter.decode_status(msg)) is not None:
            faults.setdefault(status[0], f"wheel {status[0]}: {status[1]}")
    arrays = [np.asarray(e, dtype=np.float64) for e in errors]
    return TrackingReport(
        samples=tuple(a.size for a in arrays),
        rms_radps=tuple(float(np.sqrt(np.mean(a * a))) if a.size else 0.0 for a in arrays),
        max_radps=tuple(float(np.max(np.abs(a))) if a.size else 0.0 for a in arrays),
        faults=tuple(faults[w] for w in sorted(faults)))
