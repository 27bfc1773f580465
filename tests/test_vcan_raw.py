"""Raw frames on real SocketCAN: python-can's `socketcan` bus on vcan0, observed by `candump -L`.

Also pins down how python-can reports the failures a streamer must turn into clear errors: a
full transmit queue (ENOBUFS), an interface that is down (ENETDOWN) or gone (ENXIO / ENODEV).
"""

from __future__ import annotations

import errno
import os
import subprocess
import uuid
from pathlib import Path

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from tests.vcan_support import full_tx_queue, interface_down

pytestmark = pytest.mark.vcan

needs_root = pytest.mark.skipif(os.geteuid() != 0, reason="changes interfaces: needs root")


def _frames(kind: str, count: int = 40) -> list[can.Message]:
    """`count` distinct frames: every DLC 0..8, ids spread over the 11- or 29-bit range."""
    frames = []
    for i in range(count):
        extended = kind == "extended" or (kind == "mixed" and i % 2 == 1)
        ident = (i * 0x1F3F3F7 if extended else i * 0x33) % (1 << (29 if extended else 11))
        data = bytes((i * 7 + k) % 256 for k in range(i % 9))
        frames.append(can.Message(arbitration_id=ident, is_extended_id=extended, data=data))
    return frames


def _key(frame: can.Message) -> tuple[int, bool, bytes]:
    return frame.arbitration_id, frame.is_extended_id, bytes(frame.data)


def _bus(channel: str) -> can.BusABC:
    return can.Bus(interface="socketcan", channel=channel)


@pytest.mark.parametrize("kind", ["standard", "extended", "mixed"])
def test_candump_captures_exactly_the_sent_frames_in_order(vcan_channel: str, candump,
                                                          kind: str) -> None:
    sent = _frames(kind)
    capture = candump()
    with _bus(vcan_channel) as bus:
        for frame in sent:
            bus.send(frame, timeout=1.0)
    seen = capture.stop()
    assert [(f.arbitration_id, f.is_extended_id, f.data) for f in seen] == [_key(f) for f in sent]
    assert {f.channel for f in seen} == {vcan_channel}
    assert not any(f.is_remote_frame for f in seen)


def test_candump_keeps_a_burst_beyond_the_default_receive_buffer(vcan_channel: str,
                                                                 candump) -> None:
    """3000 back-to-back frames: about ten times what a default socket buffer holds."""
    sent = [can.Message(arbitration_id=0x200, data=i.to_bytes(2, "little"), is_extended_id=False)
            for i in range(3000)]
    capture = candump()
    with _bus(vcan_channel) as bus:
        for frame in sent:
            bus.send(frame, timeout=1.0)
    assert [int.from_bytes(f.data, "little") for f in capture.stop()] == list(range(3000))


@pytest.mark.parametrize("kind", ["standard", "extended", "mixed"])
def test_second_socketcan_bus_receives_them_in_order(vcan_channel: str, kind: str) -> None:
    sent = _frames(kind)
    with _bus(vcan_channel) as tx, _bus(vcan_channel) as rx:
        for frame in sent:
            tx.send(frame, timeout=1.0)
        received = [rx.recv(timeout=10.0) for _ in sent]
        assert None not in received
        assert [_key(f) for f in received] == [_key(f) for f in sent]
        assert all(f.channel == vcan_channel for f in received)
        # Nothing beyond the sent frames, and the sender does not hear itself by default.
        assert rx.recv(timeout=0.1) is None
        assert tx.recv(timeout=0) is None


@settings(max_examples=25, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(ident=st.integers(0, (1 << 29) - 1), extended=st.booleans(),
       data=st.binary(min_size=0, max_size=8))
def test_any_classic_frame_round_trips(vcan_channel: str, ident: int, extended: bool,
                                       data: bytes) -> None:
    frame = can.Message(arbitration_id=ident if extended else ident % 2048,
                        is_extended_id=extended, data=data)
    with _bus(vcan_channel) as tx, _bus(vcan_channel) as rx:
        tx.send(frame, timeout=1.0)
        received = rx.recv(timeout=10.0)
    assert received is not None and _key(received) == _key(frame)


@needs_root
def test_txqueuelen_1_does_not_fill_vcan(vcan_channel: str, candump) -> None:
    """vcan's qdisc is `noqueue`: txqueuelen 1 plus a reader that never reads cannot produce
    ENOBUFS, and no frame is lost on the way (hence vcan_support.full_tx_queue uses a netem qdisc
    instead)."""
    qdisc = subprocess.run(["tc", "qdisc", "show", "dev", vcan_channel], capture_output=True,
                           text=True, check=True).stdout
    assert qdisc.split()[:2] == ["qdisc", "noqueue"], qdisc
    qlen_path = Path(f"/sys/class/net/{vcan_channel}/tx_queue_len")
    qlen = qlen_path.read_text().strip()
    sent = _frames("standard", 2000)
    capture = candump()
    subprocess.run(["ip", "link", "set", vcan_channel, "txqueuelen", "1"], check=True)
    try:
        assert qlen_path.read_text().strip() == "1"
        with _bus(vcan_channel) as tx, _bus(vcan_channel):  # a reader that never reads
            for frame in sent:
                tx.send(frame)  # raises can.CanOperationError (ENOBUFS) if the queue filled
    finally:
        subprocess.run(["ip", "link", "set", vcan_channel, "txqueuelen", qlen], check=True)
    assert [(f.arbitration_id, f.is_extended_id, f.data) for f in capture.stop()] == \
        [_key(f) for f in sent]


@needs_root
@pytest.mark.parametrize("timeout_s", [None, 0.5])
def test_full_transmit_queue_raises_can_operation_error_enobufs(vcan_channel: str, candump,
                                                                timeout_s: float | None) -> None:
    """The send `timeout` does not help: select() reports the socket writable, send() fails."""
    frame = can.Message(arbitration_id=0x100, data=bytes(8), is_extended_id=False)
    with _bus(vcan_channel) as bus:
        with full_tx_queue(vcan_channel):
            bus.send(frame, timeout=timeout_s)  # takes the single queue slot
            with pytest.raises(can.CanOperationError) as caught:
                bus.send(frame, timeout=timeout_s)
        capture = candump()
        bus.send(frame, timeout=1.0)  # the queue back to normal: the bus is usable again
        assert len(capture.stop()) == 1
    assert caught.value.error_code == errno.ENOBUFS
    assert isinstance(caught.value.__cause__, OSError)
    assert "No buffer space available" in str(caught.value)


@needs_root
def test_interface_down_raises_enetdown_on_send_and_recv_stays_silent(vcan_channel: str,
                                                                      candump) -> None:
    frame = can.Message(arbitration_id=0x101, data=b"\x01", is_extended_id=False)
    with _bus(vcan_channel) as bus:
        with interface_down(vcan_channel):
            with pytest.raises(can.CanOperationError) as caught:
                bus.send(frame, timeout=0.5)
            # A receiver is not told: recv on a down interface just times out.
            assert bus.recv(timeout=0.1) is None
        capture = candump()
        bus.send(frame, timeout=1.0)  # up again: the same bus sends
        assert [f.arbitration_id for f in capture.stop()] == [0x101]
    assert caught.value.error_code == errno.ENETDOWN
    assert "Network is down" in str(caught.value)


@needs_root
def test_deleted_interface_raises_enxio_on_send_enodev_on_recv_and_open() -> None:
    name = f"vcx{uuid.uuid4().hex[:8]}"
    subprocess.run(["ip", "link", "add", "dev", name, "type", "vcan"], check=True)
    subprocess.run(["ip", "link", "set", "up", name], check=True)
    bus = _bus(name)
    try:
        subprocess.run(["ip", "link", "del", name], check=True)
        with pytest.raises(can.CanOperationError) as send_error:
            bus.send(can.Message(arbitration_id=0x1, data=b"\x01"), timeout=0.5)
        with pytest.raises(can.CanOperationError) as recv_error:
            bus.recv(timeout=0.5)
    finally:
        bus.shutdown()
    assert send_error.value.error_code == errno.ENXIO
    assert recv_error.value.error_code == errno.ENODEV
    # Opening a missing interface is a plain OSError, not a can.CanError.
    with pytest.raises(OSError) as open_error:
        _bus(name)
    assert not isinstance(open_error.value, can.CanError)
    assert open_error.value.errno == errno.ENODEV
