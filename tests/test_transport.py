"""Transports: one shared contract run against each backend (python-can virtual bus,
pyserial loop://, a real pty), plus what is specific to each: CAN logs through
python-can's Logger, python-can's own configuration, bounded failures on a pty."""

from __future__ import annotations

import os
import re
import time
import uuid

import can
import pytest

from streamer.cli.common import FLAGS
from streamer.errors import InputError, TransportError
from streamer.transport import CanTransport, SerialTransport


class CanVirtualBackend:
    kind = "can"

    def __init__(self) -> None:
        self.channel = f"test-{uuid.uuid4().hex}"
        self.rx = can.Bus(interface="virtual", channel=self.channel)

    def make(self) -> CanTransport:
        return CanTransport(interface="virtual", channel=self.channel)

    def frames(self, i: int) -> tuple:
        return (can.Message(arbitration_id=0x100, data=bytes([i, 1, 2, 3, 4, 5, 6, 7]),
                            is_extended_id=False),
                can.Message(arbitration_id=0x102, data=bytes([i, 0, 1, 9]), is_extended_id=False))

    def received(self) -> list:
        out = []
        while (msg := self.rx.recv(timeout=0.05)) is not None:
            out.append((msg.arbitration_id, bytes(msg.data)))
        return out

    def expected(self, ticks: list[tuple]) -> list:
        return [(m.arbitration_id, bytes(m.data)) for tick in ticks for m in tick]

    def cleanup(self) -> None:
        self.rx.shutdown()


class SerialPtyBackend:
    kind = "serial"

    def __init__(self) -> None:
        self.master, slave = os.openpty()
        self.path = os.ttyname(slave)
        os.close(slave)
        os.set_blocking(self.master, False)

    def make(self) -> SerialTransport:
        return SerialTransport(self.path, baud=1_000_000)

    def frames(self, i: int) -> tuple:
        return (bytes([i, 1, 2, 3, 0]),)

    def received(self) -> bytes:
        time.sleep(0.05)
        try:
            return os.read(self.master, 65536)
        except BlockingIOError:
            return b""

    def expected(self, ticks: list[tuple]) -> bytes:
        return b"".join(f for tick in ticks for f in tick)

    def cleanup(self) -> None:
        os.close(self.master)


@pytest.fixture(params=[CanVirtualBackend, SerialPtyBackend], ids=["can-virtual", "serial-pty"])
def backend(request):
    b = request.param()
    yield b
    b.cleanup()


class TestTransportContract:
    def test_sends_ticks_in_order_and_counts(self, backend):
        ticks = [backend.frames(i) for i in range(5)]
        with backend.make() as transport:
            assert transport.is_open and transport.kind == backend.kind
            for tick in ticks:
                transport.send_tick(tick)
            assert transport.ticks_sent == 5
            assert transport.frames_sent == sum(len(t) for t in ticks)
            assert backend.received() == backend.expected(ticks)
        assert not transport.is_open

    def test_send_before_open_or_after_close_is_a_transport_error(self, backend):
        transport = backend.make()
        with pytest.raises(TransportError, match="not open"):
            transport.send_tick(backend.frames(0))
        transport.open()
        transport.close()
        transport.close()  # idempotent
        with pytest.raises(TransportError):
            transport.send_tick(backend.frames(0))
        with pytest.raises(TransportError, match="reopen"):
            transport.open()


def test_serial_loop_url_round_trip():
    with SerialTransport("loop://", baud=115200) as transport:
        transport.send_tick((b"\x01\x02", b"\x03\x00"))
        assert transport._port.read(4) == b"\x01\x02\x03\x00"


def test_serial_pty_with_reader_gone_is_a_clear_error():
    master, slave = os.openpty()
    path = os.ttyname(slave)
    os.close(slave)
    transport = SerialTransport(path).open()
    transport.send(b"abc\x00")
    os.close(master)
    with pytest.raises(TransportError) as info:
        for _ in range(100):
            transport.send(b"abc\x00")
    assert path in str(info.value) and "send failed" in str(info.value)
    transport.close()


def test_serial_pty_that_stops_draining_times_out_instead_of_hanging():
    master, slave = os.openpty()
    path = os.ttyname(slave)
    os.close(slave)
    transport = SerialTransport(path, write_timeout_s=0.05).open()
    started = time.monotonic()
    try:
        with pytest.raises(TransportError, match="timed out"):
            for _ in range(100_000):  # nobody reads: the pty buffer fills up
                transport.send(bytes(64))
    finally:
        transport.close()
        os.close(master)
    assert time.monotonic() - started < 30  # bounded: a hang would never get here


def test_serial_frames_larger_than_the_pty_takes_at_once_arrive_whole_and_in_order():
    """A frame the device's buffer only partly takes (the direct write's short count) is finished
    by pyserial's bounded write: a slow reader gets every byte, in order."""
    import threading
    master, slave = os.openpty()
    path = os.ttyname(slave)
    os.close(slave)
    got = bytearray()
    done = threading.Event()

    def read_slowly() -> None:
        while got_more() or not done.is_set():
            time.sleep(0.002)

    def got_more() -> bool:
        try:
            chunk = os.read(master, 1024)  # 1 KB per 2 ms: behind the writer
        except OSError:
            return False
        got.extend(chunk)
        return bool(chunk)

    os.set_blocking(master, False)
    frames = [bytes([i]) * 3000 for i in range(40)]  # 120 KB: many times a pty's buffer
    reader = threading.Thread(target=read_slowly)
    reader.start()
    try:
        with SerialTransport(path, write_timeout_s=5.0) as transport:
            for frame in frames:
                transport.send_tick((frame,))
            time.sleep(0.05)
    finally:
        done.set()
        reader.join(30)
        os.close(master)
    assert bytes(got) == b"".join(frames)


def test_serial_open_failure_names_the_port():
    with pytest.raises(TransportError, match="/dev/does-not-exist.*cannot open"):
        SerialTransport("/dev/does-not-exist").open()


def test_can_unknown_interface_is_bad_input():
    with pytest.raises(InputError, match="unknown python-can interface 'nope'"):
        CanTransport(interface="nope", channel="x")


def test_can_open_failure_is_a_transport_error():
    with pytest.raises(TransportError, match="cannot open"):
        CanTransport(interface="socketcan", channel="omni-no-such-if").open()


@pytest.mark.parametrize("channel, fix", [("vcan7", "sudo tools/setup-vcan vcan7"),
                                          ("omni-none0", "sudo ip link set omni-none0 up type can")])
def test_can_missing_socketcan_interface_names_it_and_the_fix(channel, fix):
    # a kernel without CAN refuses the socket (errno 97), one with CAN the name (errno 19): both
    # are the real python-can open on this host, and both must say which interface and what to run
    with pytest.raises(TransportError) as info:
        CanTransport(interface="socketcan", channel=channel).open()
    message = str(info.value)
    assert "\n" not in message and "Errno" not in message
    assert message.startswith(f"CAN socketcan/{channel}: cannot open: ")
    assert channel in message.split("cannot open: ")[1] and fix in message


def test_can_uses_python_can_environment_configuration(monkeypatch):
    channel = f"env-{uuid.uuid4().hex}"
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", channel)
    monkeypatch.setenv("CAN_BITRATE", "500000")
    rx = can.Bus(interface="virtual", channel=channel)
    try:
        with CanTransport() as transport:  # no options of ours at all
            transport.send(can.Message(arbitration_id=0x7, data=b"\x01", is_extended_id=False))
            assert transport.bitrate == 500000
        assert rx.recv(timeout=1.0).arbitration_id == 0x7
    finally:
        rx.shutdown()
