"""streamer.statusreader: when a page arrived (the clock fit and the silence watch read it)."""

from __future__ import annotations

import time


def test_a_frame_is_stamped_when_the_kernel_received_it_not_when_the_reader_got_to_it() -> None:
    """A reader that falls behind (a loaded host, a slow VM) reads a page 1.5 s after it came:
    its arrival is the frame's receive stamp (python-can's ``timestamp``, wall clock), carried
    onto the reader's clock; bytes, a missing, future or implausibly old stamp: the read time."""
    import can

    from streamer.statusreader import arrival_ns
    now_ns, wall_s = 50_000_000_000, 1_800_000_000.0
    late = can.Message(arbitration_id=0x106, data=bytes(8), timestamp=wall_s - 1.5)
    assert arrival_ns(late, now_ns, wall_s) == now_ns - 1_500_000_000
    assert arrival_ns(b"\x00\x01", now_ns, wall_s) == now_ns
    for stamp in (0.0, wall_s + 0.2, wall_s - 60.0):
        frame = can.Message(arbitration_id=0x106, data=bytes(8), timestamp=stamp)
        assert arrival_ns(frame, now_ns, wall_s) == now_ns


class _OnePage:
    """A CAN link that delivers one CLOCK page the kernel received ``age_s`` ago."""

    kind = "can"

    def receive_only(self, can_ids) -> None:  # the kernel's filter: nothing to filter here
        pass

    def __init__(self, age_s: float) -> None:
        import time

        import can

        import firmware_protocol as fp
        ident, data = fp.encode_can_frame(fp.StatusClock(state=0, seq=5, tick=1234),
                                          fp.DEFAULT_BASE_ID)
        self.frame = can.Message(arbitration_id=ident, data=data, is_extended_id=False,
                                 timestamp=time.time() - age_s)

    def receive(self, timeout_s: float):
        frame, self.frame = self.frame, None
        return frame


def test_the_reader_keeps_a_late_read_page_at_its_receive_time() -> None:
    import time

    import firmware_protocol as fp
    from streamer.statusreader import StatusReader
    reader = StatusReader(_OnePage(age_s=1.5), fp.DEFAULT_BASE_ID)  # type: ignore[arg-type]
    before = time.perf_counter_ns()
    reader.poll(0.0)
    assert reader.clock is not None and reader.clock[0].tick == 1234
    assert before - 1_600_000_000 < reader.clock[1] < before - 1_400_000_000


def test_on_a_bus_the_reader_takes_only_status_and_feedback_and_drains_a_backlog() -> None:
    """The reader's CAN link delivers only the firmware's STATUS and FEEDBACK ids (a busy bus's
    other traffic -- another host's rows, other nodes -- never queues in front of the handshake's
    answer); ``drain`` discards what queued before a request, and later frames still come."""
    import uuid

    import can

    import firmware_protocol as fp
    from streamer.statusreader import StatusReader
    from streamer.transport import CanTransport

    channel, base = f"reader-{uuid.uuid4().hex}", fp.DEFAULT_BASE_ID
    status = fp.encode_can_frame(fp.StatusClock(state=0, seq=5, tick=1234), base)
    with CanTransport(interface="virtual", channel=channel) as link, \
            can.Bus(interface="virtual", channel=channel) as other:
        reader = StatusReader(link, base)
        for ident in (base, base + 2, base + 3, base + 7, 0x7FF, base + 6 - 0x40):  # not for it
            other.send(can.Message(arbitration_id=ident, data=bytes(8), is_extended_id=False))
        other.send(can.Message(arbitration_id=base + 6, data=bytes(8), is_extended_id=True))
        other.send(can.Message(arbitration_id=fp.can_id("FEEDBACK_0_3", base), data=bytes(8),
                               is_extended_id=False))
        other.send(can.Message(arbitration_id=status[0], data=status[1], is_extended_id=False))
        got = []
        while (item := link.receive(0.05)) is not None:
            got.append(item.arbitration_id)
        assert got == [fp.can_id("FEEDBACK_0_3", base), base + 6], [hex(i) for i in got]
        for _ in range(300):
            other.send(can.Message(arbitration_id=status[0], data=status[1], is_extended_id=False))
        time.sleep(0.05)
        assert reader.drain() == 300 and link.receive(0.0) is None
        other.send(can.Message(arbitration_id=status[0], data=status[1], is_extended_id=False))
        assert reader.poll(1.0)[0].tick == 1234
