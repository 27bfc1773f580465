"""``--realtime`` requests say plainly what they got, and never raise."""

from __future__ import annotations

import os

from streamer.realtime import RealtimeGrant, _affinity, _fifo


def test_a_refused_priority_says_no_and_how_to_allow_it():
    grant = _fifo(1000)  # outside SCHED_FIFO's 1..99 for everyone, root included
    assert not grant.ok
    assert grant.line().startswith("SCHED_FIFO priority 1000: no (")
    assert "CAP_SYS_NICE" in grant.line()


def test_an_impossible_cpu_says_no():
    before = os.sched_getaffinity(0)
    grant = _affinity(10_000)
    assert not grant.ok and grant.line().startswith("CPU affinity: no (")
    assert os.sched_getaffinity(0) == before


def test_a_granted_request_says_yes():
    cpu = max(os.sched_getaffinity(0))
    before = os.sched_getaffinity(0)
    try:
        grant = _affinity(cpu)
    finally:
        os.sched_setaffinity(0, before)
    assert grant == RealtimeGrant(f"CPU affinity {cpu}", True, "") and grant.line().endswith(": yes")


def test_cpu_latency_request_is_held_open_or_says_why(monkeypatch, tmp_path):
    import os

    import streamer.realtime as rt
    monkeypatch.setattr(rt, "_latency_fd", None)
    monkeypatch.setattr(rt, "CPU_LATENCY_PATH", str(tmp_path / "no-such-device"))
    grant = rt._cpu_latency()
    assert not grant.ok and "no-such-device" in grant.line() and rt._latency_fd is None
    device = tmp_path / "cpu_dma_latency"  # a plain file stands in for the device node
    device.write_bytes(b"")
    monkeypatch.setattr(rt, "CPU_LATENCY_PATH", str(device))
    grant = rt._cpu_latency()
    assert grant.ok and grant.line() == "CPU wake-up latency 0 us: yes"
    os.fstat(rt._latency_fd)  # still open: the kernel keeps the request while it is
    assert device.read_bytes() == b"\x00\x00\x00\x00"  # the s32 the PM QoS interface takes
    rt.release_cpu_latency()
    assert rt._latency_fd is None
