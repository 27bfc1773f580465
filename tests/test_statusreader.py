"""streamer.statusreader: when a page arrived (the clock fit and the silence watch read it)."""

from __future__ import annotations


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
