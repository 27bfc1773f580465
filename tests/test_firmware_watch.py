"""The session watch, fed STATUS pages by hand: a new boot id, a tick counter or a counter that went
back and another session's STATE are a restart (after which the new boot's pages count for nothing);
silence counts the time the reader was awake, never a stall of this host; a trip after the session
armed is a fault, one after the LAST row played (buffered) is not."""

from __future__ import annotations

import firmware_protocol as fp
from firmware_protocol.definition import ReceiverState as S, StatusFlag
from streamer.errors import FirmwareRestart, FirmwareSilent, FirmwareTrip
from streamer.firmwarewatch import Expect, SessionWatch

MS = 1_000_000
BOOT, SESSION = 0x1234, 77


def watch(silence_ms: float | None = 50) -> SessionWatch:
    return SessionWatch(Expect(BOOT, SESSION, None if silence_ms is None else int(silence_ms * MS), 1000.0))


def state(boot: int = BOOT, session: int = SESSION, st: int = S.ARMED, status: int = 0) -> fp.StatusState:
    return fp.StatusState(st, StatusFlag(status), fp.ErrorFlag(0), boot, session)


def rows(applied: int) -> fp.StatusRows:
    return fp.StatusRows(S.ARMED, applied, 0, 0)


def test_a_new_boot_id_is_a_restart_and_its_pages_count_for_nothing():
    w = watch()
    w.page(state(), 0)
    w.page(rows(100), 1 * MS)
    w.page(rows(180), 100 * MS)
    assert w.fault is None and w.counters.get("applied") == 80
    w.page(state(boot=0x9999, st=S.DISARMED), 110 * MS)
    assert w.fault is not None and w.fault.kind == "restart" and "0x1234, now 0x9999" in w.fault.what
    w.page(rows(3), 120 * MS)  # the new boot's count: not a step of 65,000 rows
    assert w.counters.get("applied") == 80
    err = w.fault.error(500, 1000, 180)
    assert isinstance(err, FirmwareRestart)
    assert str(err).endswith("the table reached row 500 of 1000, 180 played by its last report")


def test_a_tick_or_a_counter_going_back_or_another_session_is_a_restart():
    w = watch()
    w.page(fp.StatusClock(S.ARMED, 5, 5000), 0)
    w.page(fp.StatusClock(S.ARMED, 15, 5010), 10 * MS)
    assert w.fault is None
    w.page(fp.StatusClock(S.DISARMED, 0, 12), 20 * MS)
    assert w.fault is not None and "tick counter went back from 5010 to 12" in w.fault.what
    w = watch()
    w.page(rows(500), 0)
    w.page(rows(2), 100 * MS)
    assert w.fault is not None and "applied counter went back from 500 to 2" in w.fault.what
    w = watch()
    w.page(state(session=78), 0)
    assert w.fault is not None and w.fault.kind == "restart" and "session 78, ours is 77" in w.fault.what
    # a 16-bit counter that wraps is no restart
    w = watch()
    w.page(rows(65500), 0)
    w.page(rows(40), 100 * MS)
    assert w.fault is None and w.counters.get("applied") == 76


def test_silence_counts_the_time_the_reader_was_awake_not_a_stall_of_this_host():
    w = watch(50)
    w.page(state(), 0)
    t = 0
    for _ in range(20):  # polls of 2 ms: 40 ms without a page, then a page
        t += 2 * MS
        w.idle(t)
    assert w.fault is None
    w.page(state(), t)
    # a host stall of 500 ms (one late poll) then pages that waited: no fault
    w.idle(t + 500 * MS)
    w.page(state(), t + 500 * MS)
    assert w.fault is None
    t += 500 * MS
    for _ in range(30):  # 60 ms awake without a page
        t += 2 * MS
        w.idle(t)
    assert w.fault is not None and w.fault.kind == "silence"
    assert isinstance(w.fault.error(1, 2, None), FirmwareSilent)
    assert "nothing played by its last report" in str(w.fault.error(1, 2, None))
    quiet = watch(None)  # no silence fault (a dry run's live stream, no handshake)
    for k in range(100):
        quiet.idle(k * 2 * MS)
    assert quiet.fault is None


def test_a_trip_after_arming_is_a_fault_one_after_the_last_row_is_not():
    w = watch()
    w.page(state(status=StatusFlag.WATCHDOG, st=S.DISARMED), 0)  # a trip of before the session armed
    assert w.fault is None
    w.page(state(), 10 * MS)
    w.page(state(status=StatusFlag.WATCHDOG, st=S.STOPPING), 20 * MS)
    assert w.fault is not None and w.fault.kind == "trip"
    assert isinstance(w.fault.error(1, 2, 1), FirmwareTrip)
    w = watch()
    w.end_position = 100
    w.page(state(), 0)
    w.page(fp.StatusClock(S.ARMED, 100, 5000), 10 * MS)  # the play index past the LAST row
    w.page(state(status=StatusFlag.WATCHDOG, st=S.STOPPING), 30 * MS)
    w.page(fp.StatusFaults(S.STOPPING, 1, 0, 0), 31 * MS)
    w.page(fp.StatusFaults(S.STOPPING, 2, 0, 0), 32 * MS)
    assert w.fault is None and w.counters.get("watchdog_trips") == 1
    w.page(state(st=S.LATCHED), 40 * MS)
    assert w.fault is not None and w.fault.kind == "latch"


def test_the_clock_is_fitted_from_the_latest_page_of_each_read():
    w = watch()
    tick = 1000
    for k in range(40):  # a read of 3 pages every 30 ms, all stamped when read, clock 2 % slow
        t = int(k * 30 * 1.02 * MS) + 3 * MS
        for j in range(3):
            tick += 10
            w.page(fp.StatusClock(S.ARMED, 0, tick), t)
        w.idle(t)
    assert w.clock.pages == 40 and abs(w.clock.ppm - 20000) < 500, w.clock.ppm
