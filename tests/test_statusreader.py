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
