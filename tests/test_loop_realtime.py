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
