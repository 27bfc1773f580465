"""Sessions in the receiver (protocol 3), C and Python twin on the same scripts (the cross-test's
``check``): a restarted firmware (new boot id) never arms from the stream that began before its
boot; arming is an edge of a session (boot, an accepted handshake, a STOP 0..2, then only a live
stream's first rows); rows not ahead of the last applied seq never play; an EMERGENCY in buffered
mode is released by STOP 0..2 and a new handshake; a CONFIG of another session while armed is
BUSY; the STATE pages carry the boot id and the session, the CLOCK page the free-running tick with
the play position; counters do not wrap at 256; a STOP or CLEAR that finds the event FIFO full is
not lost or half-taken."""

from __future__ import annotations

from firmware_protocol import (ConfigResult, ControlClear, Flag, Mode, ReceiverState, StatusBuffer,
                               StatusClock, StatusCounters, StatusEchoB, StatusFaults, StatusRows,
                               StatusState, StopReason)
from firmware_protocol.receiver import EVENTS, ReceiverConfig

from .receiver_cross_support import check, counter, drivers, needs_gcc, pages, states  # noqa: F401 (fixture)
from .receiver_scripts import PLAY, boot, can_tick, config, control, outputs, serial_tick, stop, ticks

E, Q, L, S = int(Flag.ENABLE), int(Flag.QUEUE), int(Flag.LAST), int(Flag.STOP)
pytestmark = needs_gcc


def live(cfg, seqs, value=100, link="can", flags=E) -> list:
    """One live row per firmware tick, seq from ``seqs``, every wheel at ``value`` LSB."""
    events = []
    for seq in seqs:
        row = [value] * cfg.wheels
        events += (can_tick(cfg, row, seq & 0xFFFF, flags) if link == "can"
                   else serial_tick(row, seq & 0xFFFF, flags)) + ticks(1)
    return events


def queued(cfg, seqs, value=100, last=None) -> list:
    events = []
    for seq in seqs:
        events += can_tick(cfg, [value] * cfg.wheels, seq, E | Q | (L if seq == last else 0))
    return events


def armed_ticks(trace, start=0, end=None) -> int:
    return states(trace)[start:end].count("ARMED")


def of(kind, found):
    return [(k, p) for k, p in found if isinstance(p, kind)]


def test_a_restarted_firmware_never_arms_from_the_old_stream(drivers):
    cfg = ReceiverConfig(3, accel_step_lsb=20, boot_id=0x1111)
    for link in ("can", "serial"):
        events = live(cfg, range(0, 300), link=link)            # armed from seq 0
        events += boot(0x2222) + live(cfg, range(300, 700), link=link)  # reset mid-stream; the host goes on
        events += live(cfg, range(0, 50), link=link)             # a new stream from seq 0 arms again
        trace = check(drivers, cfg, events)
        assert armed_ticks(trace, 0, 300) >= 295
        assert armed_ticks(trace, 300, 700) == 0                 # not one ARMED tick from the old stream
        assert armed_ticks(trace, 700) >= 45                     # arming still works: a new stream
        assert counter(trace, "ignored", 699) == 400             # every old row seen and refused
        if link == "can":
            found = pages(trace)
            boots = {p.boot_id for k, p in of(StatusState, found) if k < 300}
            assert boots == {0x1111} and {p.boot_id for k, p in of(StatusState, found) if k >= 300} == {0x2222}
            clock_after = [p.tick for k, p in of(StatusClock, found) if k >= 300]
            assert clock_after and clock_after[0] < 300          # the tick counter started again


def test_arming_is_an_edge_of_the_handshake_session(drivers):
    cfg = ReceiverConfig(3, accel_step_lsb=20)
    events = live(cfg, range(0, 100)) + ticks(30)                # boot edge: armed, then a trip
    events += live(cfg, range(130, 200))                         # the stream goes on: no edge, no arm
    events += stop(cfg, StopReason.OPERATOR_ABORT) + live(cfg, range(200, 240))  # STOP, not restarted
    events += config(cfg, Mode.LIVE, session=0x0A0A) + ticks(1)  # a handshake: the session's edge
    events += live(cfg, range(50, 80))                           # ... but not on a stream begun before it
    events += config(cfg, Mode.LIVE, session=0x0B0B) + ticks(1)
    events += live(cfg, range(0, 100))                           # its first ENABLE row arms
    events += config(cfg, Mode.LIVE, session=0x0C0C) + ticks(1)  # another host while armed: BUSY
    events += live(cfg, range(100, 150)) + live(cfg, range(150, 160), 0, flags=E | S)
    events += stop(cfg, 0) + ticks(20)
    trace = check(drivers, cfg, events)
    armed = [k for k, s in enumerate(states(trace)) if s == "ARMED"]
    trip = 100 + 20
    assert armed[0] == 0 and max(k for k in armed if k < 250) < trip
    assert not [k for k in armed if trip <= k < 272]             # 140 rows after the trip: never
    assert counter(trace, "watchdog_trips") == 1
    found = pages(trace)
    results = [int(p.result) for _, p in of(StatusEchoB, found)]
    assert results == [0, 0, int(ConfigResult.BUSY)]
    sessions = [p.session for k, p in of(StatusState, found)]
    assert sessions[0] == 0 and 0x0A0A in sessions and sessions[-1] == 0x0B0B  # BUSY changed nothing
    assert armed_ticks(trace, 272, 372) == 100                   # the session armed on its row 0
    busy_tick = next(k for k, p in of(StatusEchoB, found) if p.result)
    assert states(trace)[busy_tick] == "ARMED" and states(trace)[busy_tick + 1] == "ARMED"


def test_rows_not_ahead_of_the_last_applied_never_play(drivers):
    cfg = ReceiverConfig(3, accel_step_lsb=1000)
    events = live(cfg, range(0, 100), 100)
    events += live(cfg, [10], 5000) + live(cfg, [99], 5000)      # a replayed stale row, a duplicate
    events += live(cfg, [100 + 2000], 5000)                      # far beyond the window
    events += live(cfg, range(100, 110), 200)                    # the stream goes on
    events += live(cfg, [50] * 30, 5000)                         # only stale rows: the watchdog trips
    trace = check(drivers, cfg, events + ticks(200))
    outs = [out for _, out in outputs(trace)]
    assert all(abs(w) <= 200 for out in outs for w in out)       # 5000 never reached the output
    # 2 stale rows, then 20 of the 30 (the watchdog trips at the 20th; the rest come too late)
    assert counter(trace, "stale") == 22 and counter(trace, "duplicates") == 1
    assert counter(trace, "watchdog_trips") == 1 and states(trace)[-1] == "DISARMED"
    rows = of(StatusRows, pages(trace))
    assert rows and rows[-1][1].stale == 23                      # stale + duplicates on the wire


def test_live_seq_wraps_through_zero_within_the_window(drivers):
    cfg = ReceiverConfig(3, accel_step_lsb=1000)
    seqs = [0] + [1 + 1000 * k for k in range(1, 70)]            # 70 rows, up to seq 69001 mod 65536
    trace = check(drivers, cfg, live(cfg, seqs))
    assert armed_ticks(trace) == 70 and counter(trace, "applied") == 70 and counter(trace, "stale") == 0
    assert counter(trace, "seq_gaps") == 69


def test_an_emergency_in_buffered_mode_is_released_by_stop_and_a_new_handshake(drivers):
    cfg = ReceiverConfig(3, accel_step_lsb=50)
    events = config(cfg, Mode.BUFFERED, session=0x1001) + ticks(1) + control(cfg, ControlClear(0))
    events += queued(cfg, range(0, 200)) + control(cfg, PLAY) + ticks(50)
    events += stop(cfg, StopReason.EMERGENCY) + ticks(10)
    events += config(cfg, Mode.BUFFERED, session=0x1002) + ticks(1)  # refused: LATCHED
    events += control(cfg, PLAY) + ticks(5)                       # ignored while LATCHED
    events += stop(cfg, StopReason.END_OF_TABLE) + ticks(1)
    events += config(cfg, Mode.BUFFERED, session=0x1003) + ticks(1)  # released
    events += control(cfg, ControlClear(0)) + queued(cfg, range(0, 60), last=59) + control(cfg, PLAY)
    events += ticks(80) + stop(cfg, 0) + ticks(10)
    trace = check(drivers, cfg, events)
    seen = states(trace)
    latched = seen.index("LATCHED")
    released = next(k for k in range(latched, len(seen)) if seen[k] != "LATCHED")
    assert seen[latched:released].count("LATCHED") >= 17 and "ARMED" not in seen[latched:released]
    assert armed_ticks(trace, released) >= 58                    # the new session played its table
    found = pages(trace)
    results = [int(p.result) for _, p in of(StatusEchoB, found)]
    assert results == [0, int(ConfigResult.LATCHED), 0]
    assert [p.session for _, p in of(StatusState, found)][-1] == 0x1003
    assert counter(trace, "emergencies") == 1 and seen[-1] == "DISARMED"


def test_hold_and_clear_pause_a_session_an_underrun_ends_it(drivers):
    cfg = ReceiverConfig(3, accel_step_lsb=50)
    events = config(cfg, Mode.BUFFERED) + ticks(1) + control(cfg, ControlClear(0))
    events += queued(cfg, range(0, 100)) + control(cfg, PLAY) + ticks(20)
    events += control(cfg, control_hold()) + ticks(10) + control(cfg, PLAY) + ticks(20)  # resumes armed
    events += ticks(100)                                         # the ring runs dry: underrun
    events += control(cfg, ControlClear(0)) + queued(cfg, range(0, 40)) + control(cfg, PLAY) + ticks(50)
    events += config(cfg, Mode.BUFFERED, session=0x2222) + ticks(1)  # a new session arms again
    events += control(cfg, ControlClear(0)) + queued(cfg, range(0, 40), last=39) + control(cfg, PLAY)
    events += ticks(60) + stop(cfg, 0) + ticks(10)
    trace = check(drivers, cfg, events)
    assert counter(trace, "underruns") == 2                       # the second PLAY after the underrun
    runs = [k for k in range(1, len(states(trace))) if states(trace)[k] == "ARMED" != states(trace)[k - 1]]
    assert len(runs) == 3                                          # play, resume after HOLD, new session
    underrun = next(k for k in range(len(states(trace))) if counter(trace, "underruns", k))
    assert runs[2] > underrun + 50                                 # nothing armed between


def control_hold():
    from firmware_protocol import ControlHold
    return ControlHold()


def test_status_pages_carry_the_session_and_the_clock(drivers):
    cfg = ReceiverConfig(4, accel_step_lsb=50, rate_mhz=1_000_000, boot_id=0xBEEF)
    events = ticks(250) + config(cfg, Mode.BUFFERED, session=0x4242) + ticks(5)
    events += control(cfg, ControlClear(7)) + queued(cfg, range(7, 207), last=206) + ticks(30)
    events += control(cfg, PLAY) + ticks(250) + stop(cfg, 0) + ticks(30)
    trace = check(drivers, cfg, events)
    found = pages(trace)
    idle = [k for k, p in of(StatusClock, found) if k < 250]
    assert idle == [99, 199]                                      # no session: a 100 ms heartbeat
    session = [(k, p) for k, p in of(StatusClock, found) if 250 <= k < 540]
    ks = [k for k, _ in session]
    assert max(b - a for a, b in zip(ks, ks[1:])) <= 10           # every period while the session is open
    for k, p in session:
        assert p.tick == k + 1                                    # the free-running tick of that tick line
    playing = [p for _, p in session if p.state == ReceiverState.ARMED and p.seq < 207]
    assert len(playing) >= 15 and len({p.tick - p.seq for p in playing}) == 1  # a row per tick
    assert {p.boot_id for _, p in of(StatusState, found)} == {0xBEEF}
    assert {p.session for k, p in of(StatusState, found) if k > 250} == {0x4242}
    buffers = of(StatusBuffer, found)
    assert buffers and buffers[-1][1].play == 207


def test_counters_do_not_wrap_at_256(drivers):
    cfg = ReceiverConfig(3, accel_step_lsb=50)
    events = []
    for seq in range(300):                                       # 300 ticks with a CRC error each
        tick = can_tick(cfg, [1, 2, 3], seq, E)
        sync = tick[-1]
        tick[-1] = sync[:5] + (sync[5][:3] + bytes([sync[5][3] ^ 0xFF]),)
        events += tick + ticks(1)
    trace = check(drivers, cfg, events + ticks(20))
    counters = of(StatusCounters, pages(trace))
    faults = of(StatusFaults, pages(trace))
    assert counters[-1][1].crc_errors == 300 and faults[-1][1].rx_errors == 300


def test_a_full_fifo_loses_no_stop_and_starts_no_epoch_the_tick_misses(drivers):
    cfg = ReceiverConfig(3, accel_step_lsb=50)
    events = live(cfg, range(0, 20))
    burst = []
    for seq in range(20, 20 + EVENTS):                           # fill the FIFO within one tick
        burst += can_tick(cfg, [100] * 3, seq, E)
    events += burst + stop(cfg, StopReason.EMERGENCY) + stop(cfg, 0) + ticks(1)  # both kept aside
    events += ticks(20)
    # buffered: a CLEAR that finds the FIFO full is dropped whole; the queue still plays
    events += stop(cfg, 0) + ticks(1) + config(cfg, Mode.BUFFERED) + ticks(1) + control(cfg, ControlClear(0))
    events += queued(cfg, range(0, 100), last=99) + control(cfg, PLAY) + ticks(10)
    events += [("can", 0x107, False, False, 1, bytes([3]))] * EVENTS + control(cfg, ControlClear(500))
    events += ticks(150)
    trace = check(drivers, cfg, events)
    assert counter(trace, "emergencies") == 1 and "LATCHED" in states(trace)  # the emergency dominated
    assert counter(trace, "overflow") >= 1 and counter(trace, "underruns") == 0
    assert counter(trace, "holes") == 0 and counter(trace, "applied") >= 100 + 20
