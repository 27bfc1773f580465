"""The receiver state machine in C (firmware_protocol/c/omni_receiver.h, driven by
tests/c/omni_rx_driver.c) and its Python twin (firmware_protocol.receiver) fed the same event
scripts print the same trace, tick for tick: state, seq, applied outputs, every counter and every
STATUS frame sent.  Scripts are generated (faulty live CAN and serial streams, handshakes,
buffered refills with holes, underruns, STOP with a full ring) and drawn by hypothesis.  In every
trace no applied output moves by more than the accel step between two ticks, and DISARMED means
zero output."""

from __future__ import annotations

import random

import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from firmware_protocol import ControlClear, ControlConfigB, Flag, Mode, StatusFlag, StopReason
from firmware_protocol.definition import END_WAIT_MS
from firmware_protocol.receiver import ReceiverConfig

from .receiver_cross_support import check, counter, drivers, pages, states  # noqa: F401 (fixture)
from .receiver_scripts import (HOLD, PLAY, can, can_tick, config, control, outputs, ramp_table,
                               serial_tick, stop, ticks)

E, Q, L, S = int(Flag.ENABLE), int(Flag.QUEUE), int(Flag.LAST), int(Flag.STOP)

pytestmark = pytest.mark.usefixtures("gcc_tool")


# ---- generated live streams ---------------------------------------------------------------

def faulty_live_can(cfg: ReceiverConfig, seed: int) -> list:
    """A live stream from seq 0 with every kind of fault; silence past the watchdog at row 60 (the
    stream then goes on: it must not re-arm), a STOP at row 100 after which the host starts again
    from seq 0 (a new stream: it arms), the safe-stop ramp, STOP."""
    rng = random.Random(seed)
    table = ramp_table(cfg.wheels, 200, cfg.accel_step_lsb, seed)
    events, seq = ticks(3), 0
    for k, row in enumerate(table):
        tick = can_tick(cfg, row, seq, E)
        fault = rng.randrange(14)
        if fault == 0:  # flipped bit in a setpoint payload
            bad = bytearray(tick[0][5])
            bad[rng.randrange(8)] ^= 1 << rng.randrange(8)
            tick[0] = tick[0][:5] + (bytes(bad),)
        elif fault == 1:  # lost setpoint frame
            del tick[rng.randrange(len(tick) - 1)]
        elif fault == 2:  # lost SYNC
            del tick[-1]
        elif fault == 3:  # duplicated tick (the same frames again before the next firmware tick)
            tick = tick + tick
        elif fault == 4:  # extended, remote, DLC code 9..15, wrong DLC copies of the block's frames
            i, d = tick[-1][1], tick[-1][5]
            tick = [("can", i, True, False, 4, d), ("can", i, False, True, 0, b""),
                    ("can", i, False, False, rng.randrange(9, 16), d + bytes(4)),
                    ("can", i - 2, False, False, 7, bytes(7))] + tick
        elif fault == 5:  # other nodes' traffic
            tick = can([(cfg.base_id + 8, bytes(8)), (cfg.base_id - 1, bytes(2))]) + tick
        elif fault == 6:  # the host skipped rows: a seq gap and a jump the ramp absorbs
            seq += rng.randrange(2, 6)
            tick = can_tick(cfg, [v + 5 * cfg.accel_step_lsb for v in row], seq, E)
        events += tick
        events += ticks(0 if fault == 7 else 2 if fault == 8 else 1)  # two rows per tick / a hold
        if k == 60:  # silence past the watchdog; the stream then goes on: no session edge
            events += ticks(25)
        if k == 100:  # STOP, then the host starts a new stream at seq 0: the session edge arms
            events += stop(cfg, StopReason.OPERATOR_ABORT) + ticks(2)
            seq = -1
        seq = (seq + 1) & 0xFFFF
    for k in range(12):  # the host's safe-stop ramp ticks
        events += can_tick(cfg, [0] * cfg.wheels, seq + k, E | S) + ticks(1)
    return events + stop(cfg, StopReason.END_OF_TABLE) + ticks(30)


def emergency_then_enable(cfg: ReceiverConfig, link: str) -> list:
    """Live: EMERGENCY latches; STOP 0 and a row without ENABLE release it; the old stream going on
    does not arm; a new stream from seq 0 does (ramp-in); an unknown reason latches too."""
    tick = can_tick if link == "can" else (lambda c, w, s, f: serial_tick(w, s, f))
    big = [30 * cfg.accel_step_lsb] * cfg.wheels
    events = []
    for seq in range(40):
        events += tick(cfg, [min(v, seq * cfg.accel_step_lsb) for v in big], seq, E) + ticks(1)
    events += stop(cfg, StopReason.EMERGENCY, link, 40) + ticks(3)
    for seq in range(40, 50):  # ENABLE ticks are ignored while LATCHED
        events += tick(cfg, big, seq, E) + ticks(1)
    events += stop(cfg, StopReason.END_OF_TABLE, link, 50) + ticks(1)
    for seq in range(50, 55):  # still no row without ENABLE: ignored
        events += tick(cfg, big, seq, E) + ticks(1)
    events += tick(cfg, [0] * cfg.wheels, 55, 0) + ticks(1)  # disabled tick: released
    for seq in range(56, 70):  # the old stream goes on: not a stream that restarted, never arms
        events += tick(cfg, big, seq, E) + ticks(1)
    for seq in range(0, 64):  # a new stream from seq 0 arms: ramp-in from zero
        events += tick(cfg, big, seq, E) + ticks(1)
    events += stop(cfg, 9, link, 64) + ticks(5)  # an unknown reason latches too
    return events + stop(cfg, 0, link, 65) + ticks(40)


def armed_runs(trace: list[str]) -> list[tuple[int, int]]:
    """(first, last + 1) tick index of each run of ARMED ticks."""
    runs: list[tuple[int, int]] = []
    for k, state in enumerate(states(trace)):
        if state == "ARMED":
            runs[-1:] = [(runs[-1][0], k + 1)] if runs and runs[-1][1] == k else runs[-1:] + [(k, k + 1)]
    return runs


@pytest.mark.parametrize("wheels, base_id, seed", [(3, 0x100, 1), (4, 0x100, 2), (5, 0x7F0, 3), (8, 0x000, 4)])
def test_faulty_live_can_stream(drivers, wheels, base_id, seed):
    cfg = ReceiverConfig(wheels, base_id, accel_step_lsb=25)
    trace = check(drivers, cfg, faulty_live_can(cfg, seed))
    for name in ("crc", "missing", "bad_frame", "seq_gaps", "duplicates", "overwritten", "watchdog_trips",
                 "ramp_ticks", "ignored", "applied"):
        assert counter(trace, name) > 0, name
    assert "STOPPING" in states(trace) and states(trace)[-1] == "DISARMED"
    # armed twice: from the start to the watchdog trip, and from the restart after the STOP; the
    # rows between the trip and the STOP (the stream going on) never armed
    assert counter(trace, "watchdog_trips") == 1 and counter(trace, "stops") == 2
    runs = armed_runs(trace)
    assert len(runs) == 2, runs
    trip_tick = next(k for k in range(len(states(trace))) if counter(trace, "watchdog_trips", k))
    assert runs[0][1] == trip_tick and runs[1][0] > trip_tick + 40


@pytest.mark.parametrize("link", ["can", "serial"])
def test_emergency_latches_until_stop_then_a_new_stream(drivers, link):
    cfg = ReceiverConfig(3, accel_step_lsb=40)
    trace = check(drivers, cfg, emergency_then_enable(cfg, link))
    seen = states(trace)
    first_latch = seen.index("LATCHED")
    released = seen.index("STOPPING", first_latch)
    rearmed = seen.index("ARMED", first_latch)
    assert seen[first_latch:released].count("LATCHED") >= 19  # ignored ticks stayed latched
    assert rearmed - released >= 14  # the old stream's 14 rows after the release did not arm
    assert counter(trace, "emergencies") == 2 and seen[-1] == "LATCHED"
    assert max(abs(w) for _, out in outputs(trace)[first_latch:released] for w in out[:1]) > 0  # ramped, not cut


def test_serial_stream_with_wrong_counts_and_noise(drivers):
    cfg = ReceiverConfig(4, accel_step_lsb=30)
    rng = random.Random(5)
    events = ticks(2)
    for seq, row in enumerate(ramp_table(4, 120, 30, 5)):
        frame = serial_tick(row, seq, E)[0][1]
        pick = rng.randrange(8)
        if pick == 0:
            frame = serial_tick(row[:3], seq, E)[0][1]  # n = 3 for a 4-wheel base
        elif pick == 1:
            frame = frame[:5] + bytes([frame[5] ^ 0x10]) + frame[6:]
        elif pick == 2:  # split across two feeds
            events.append(("serial", frame[:4]))
            frame = frame[4:]
        elif pick == 3:
            frame = bytes(rng.randrange(1, 256) for _ in range(30)) + b"\x00" + frame
        events.append(("serial", frame))
        events += ticks(1)
    trace = check(drivers, cfg, events + stop(cfg, 0, "serial") + ticks(20))
    assert counter(trace, "wrong_count") > 0 and counter(trace, "serial") > 0 and counter(trace, "applied") > 50


# ---- handshake ---------------------------------------------------------------------------

@pytest.mark.parametrize("link", ["can", "serial"])
def test_handshake_answers_and_flags_every_mismatch(drivers, link):
    cfg = ReceiverConfig(3, accel_step_lsb=40, modes=Mode.LIVE | Mode.BUFFERED)
    events = ticks(1) + config(cfg, Mode.LIVE, link) + ticks(1)
    for change in ({"wheels": 4}, {"scale": 0.001}, {"rate_mhz": 500_000}, {"accel_step": 41},
                   {"accel_step": 0}):
        events += config(cfg, Mode.LIVE, link, **change) + ticks(1)
    events += config(cfg, Mode(3), link) + ticks(1)  # two mode bits
    events += control(cfg, ControlConfigB(7, 40, 0.01), link) + ticks(1)  # CONFIG_B alone: incomplete
    full = config(cfg, Mode.LIVE, link)  # SESSION, CONFIG_A, CONFIG_B
    events += full[:2] + control(cfg, PLAY, link) + full[2:] + ticks(1)  # something between A and B
    events += config(cfg, Mode.LIVE, link, token=1)[:2] + config(cfg, Mode.LIVE, link, token=2)[2:] + ticks(1)
    events += config(cfg, Mode.LIVE, link, token=3)[:1] + config(cfg, Mode.LIVE, link, token=4)[1:] + ticks(1)
    events += config(cfg, Mode.LIVE, link, session=None) + ticks(1)  # a protocol-2 host: no SESSION
    events += config(cfg, Mode.LIVE, link, session=0) + ticks(1)  # session 0 is no session
    events += can_tick(cfg, [0, 0, 0], 0, E) + ticks(1) + config(cfg, Mode.BUFFERED, link) + ticks(1)  # busy
    trace = check(drivers, cfg, events)
    echoes = [line for line in trace if line.startswith("TXC") and line.split()[2].startswith("03")]
    results = [int(line.split()[2][2:4], 16) for line in echoes]
    assert results == [0, 1, 2, 4, 8, 8, 16, 32, 32, 32, 32, 32, 32, 64]
    assert counter(trace, "config_errors") == 13


# ---- buffered playback ---------------------------------------------------------------------

def queued(cfg, rows, seq0: int, link: str, skip=(), last: bool = False) -> list:
    """Queued rows seq0, seq0 + 1, ...; the last one flagged LAST if ``last``."""
    events = []
    for k, row in enumerate(rows):
        if k in skip:
            continue
        flags = E | Q | (L if last and k == len(rows) - 1 else 0)
        events += can_tick(cfg, row, seq0 + k, flags) if link == "can" else serial_tick(row, seq0 + k, flags)
    return events


@pytest.mark.parametrize("link, rows", [("can", 256), ("serial", 256), ("can", 16), ("serial", 16)])
def test_buffered_refills_with_holes_then_underrun(drivers, link, rows):
    cfg = ReceiverConfig(3, accel_step_lsb=30)
    table = ramp_table(3, 300, 30, 7)
    seq0, lead, burst = 65400, min(rows, 100) - 4, 2 if rows > 100 else 1  # never more than the ring holds
    events = config(cfg, Mode.BUFFERED, link) + ticks(1) + control(cfg, ControlClear(seq0), link)
    events += queued(cfg, table[:lead], seq0, link, skip={5}) + control(cfg, PLAY, link)
    sent = lead
    holes = {140, 141, 190}
    while sent < 260:  # refill 2 rows per tick, resend the row skipped at 5 once, stop refilling at 260
        batch = [k for k in range(sent, min(sent + burst, 260)) if k not in holes]
        events += ticks(1)
        for k in batch:
            events += queued(cfg, [table[k]], (seq0 + k) & 0xFFFF, link)
        if sent == lead:
            events += queued(cfg, [table[5]], seq0 + 5, link)
        events += queued(cfg, [table[0]], seq0 + sent + rows, link)  # beyond the ring: rejected
        sent += burst
    events += ticks(300)  # the ring runs dry before LAST: underrun
    trace = check(drivers, cfg, events, rows)
    assert counter(trace, "holes") >= 2 and counter(trace, "underruns") == 1
    assert counter(trace, "rejected_rows") > 0 and states(trace)[-1] == "DISARMED"
    assert counter(trace, "watchdog_trips") == 0


@pytest.mark.parametrize("link", ["can", "serial"])
def test_buffered_stop_with_a_full_ring_ramps_at_once(drivers, link):
    cfg = ReceiverConfig(4, accel_step_lsb=20)
    table = [[min(20 * k, 2000)] * 4 for k in range(250)]
    events = config(cfg, Mode.BUFFERED, link) + ticks(1) + control(cfg, ControlClear(3), link)
    events += queued(cfg, table, 3, link, last=True) + control(cfg, PLAY, link) + ticks(150)
    events += stop(cfg, StopReason.OPERATOR_ABORT, link) + ticks(1)
    events += control(cfg, PLAY, link) + ticks(120)  # ignored while STOPPING
    events += control(cfg, PLAY, link) + ticks(3)  # the queue is gone: PLAY underruns, nothing moves
    events += control(cfg, ControlClear(500), link) + queued(cfg, table[:50], 500, link)
    events += control(cfg, PLAY, link) + ticks(20) + control(cfg, HOLD, link) + ticks(30)  # ramp, keep the queue
    events += control(cfg, PLAY, link) + ticks(60) + stop(cfg, 0, link) + ticks(5)
    trace = check(drivers, cfg, events)
    ticks_out = outputs(trace)
    at_stop = 1 + 150 + 1 - 1
    assert ticks_out[at_stop][0] == "STOPPING" and ticks_out[at_stop][1][0] < ticks_out[at_stop - 1][1][0]
    assert counter(trace, "underruns") == 2 and counter(trace, "ignored") >= 1
    assert states(trace)[-1] == "DISARMED"


@pytest.mark.parametrize("link", ["can", "serial"])
def test_buffered_table_end_ramps_out_without_waiting_for_the_host(drivers, link):
    """The LAST row plays for its tick, then the output ramps to zero at once (status STOPPED) as a
    STOP reason 0 would: a host whose STOP comes 200 ms late (ten watchdog periods) trips nothing;
    the session's pages go on until that STOP, and nothing arms again in it."""
    cfg = ReceiverConfig(4, accel_step_lsb=20)
    table = [[min(20 * k, 1500), -min(15 * k, 900), 0, 7] for k in range(120)]  # ends at speed
    events = config(cfg, Mode.BUFFERED, link) + ticks(1) + control(cfg, ControlClear(40), link)
    events += queued(cfg, table, 40, link, last=True) + control(cfg, PLAY, link) + ticks(120 + 200)
    events += queued(cfg, table[:3], 160, link) + ticks(3)  # rows past the end: never played
    events += stop(cfg, StopReason.END_OF_TABLE, link) + ticks(5)
    trace = check(drivers, cfg, events)
    out = outputs(trace)
    last = 120  # the CONFIG tick, then row k at tick 1 + k (PLAY takes effect in its tick)
    assert out[last] == ("ARMED", tuple(table[-1]))  # the LAST row, exact, for its tick
    after = [w for _, w in out[last:]]
    assert out[last + 1][0] == "STOPPING"
    assert all(abs(b) <= abs(a) and abs(a - b) <= 20 for x, y in zip(after, after[1:])
               for a, b in zip(x, y))  # the ramp: only down, one accel step a tick at most
    assert states(trace)[last + 74:last + 76] == ["STOPPING", "DISARMED"]  # 1500 LSB at 20 a tick
    assert "ARMED" not in states(trace)[last + 1:]
    assert counter(trace, "watchdog_trips") == 0 and counter(trace, "underruns") == 0
    status = [int(line.split()[5]) for line in trace if line.startswith("T ")]
    assert status[last + 1] & int(StatusFlag.STOPPED) and not status[-6] & int(StatusFlag.WATCHDOG)
    if link == "can":  # the session's STATE pages every period until the host's STOP
        seen = sorted({k for k, page in pages(trace) if type(page).__name__ == "StatusState"})
        assert all(b - a <= 10 for a, b in zip(seen, seen[1:]) if a < len(out) - 6), seen


@pytest.mark.parametrize("link", ["can", "serial"])
def test_after_a_tables_end_another_session_is_busy_until_the_stop_or_the_end_wait(drivers, link):
    """After a buffered table's end, another session's CONFIG is answered BUSY for OMNI_END_WAIT_MS
    (the first host confirms its end undisturbed) or until that session's STOP; then it is taken."""
    cfg = ReceiverConfig(3, accel_step_lsb=20)
    wait = cfg.rate_mhz * END_WAIT_MS // 1_000_000  # ticks
    table = [[min(20 * k, 300)] * 3 for k in range(50)]

    def played(late: list) -> list:
        events = config(cfg, Mode.BUFFERED, link) + ticks(1) + control(cfg, ControlClear(0), link)
        return events + queued(cfg, table, 0, link, last=True) + control(cfg, PLAY, link) + ticks(60) + late

    other = config(cfg, Mode.BUFFERED, link, token=9, session=0x1234)
    sessions = lambda trace: [int(line.split("|")[0].split()[9]) for line in trace if line.startswith("T ")]
    # within the wait (ramping out at first, then DISARMED): BUSY, the first session keeps the
    # firmware; past it: taken
    trace = check(drivers, cfg, played(other + ticks(2) + ticks(wait - 70) + other + ticks(2)
                                       + ticks(60) + other + ticks(2)))
    assert counter(trace, "config_errors", 62) == 1 and sessions(trace)[62] == 0x5E55
    assert counter(trace, "config_errors", wait - 6) == 2 and sessions(trace)[wait - 6] == 0x5E55
    assert counter(trace, "config_errors") == 2 and sessions(trace)[-1] == 0x1234
    # the first host's STOP closes it at once
    trace = check(drivers, cfg, played(ticks(30) + stop(cfg, StopReason.END_OF_TABLE, link) + ticks(2)
                                       + other + ticks(2)))
    assert counter(trace, "config_errors") == 0 and sessions(trace)[-1] == 0x1234


# ---- hypothesis ---------------------------------------------------------------------------

ACTIONS = st.one_of(
    st.tuples(st.just("row"), st.integers(-3, 3), st.sampled_from([E, E, E, 0, E | S, E | L])),
    st.tuples(st.just("jump"), st.integers(-2000, 2000)),
    st.tuples(st.just("ticks"), st.integers(0, 30)),
    st.tuples(st.just("fault"), st.integers(0, 7)),
    st.tuples(st.just("stop"), st.sampled_from([0, 1, 2, 3, 7])),
    st.tuples(st.just("config"), st.sampled_from([Mode.LIVE, Mode.BUFFERED]), st.booleans()),
    st.tuples(st.just("control"), st.sampled_from(["play", "hold", "clear"])),
    st.tuples(st.just("queue"), st.integers(1, 40), st.integers(0, 5)),
    st.tuples(st.just("err"), st.integers(0, 31)),
    st.tuples(st.just("restart"), st.integers(0, 7)),          # the host starts a new stream at this seq
    st.tuples(st.just("stale"), st.integers(1, 3000)),         # a row this far behind the stream
    st.tuples(st.just("boot"), st.integers(0, 0xFFFF)),        # the firmware resets
)


def build(cfg: ReceiverConfig, actions, link: str) -> list:
    """Events of a random host: live rows (small steps or jumps), faults, stops, handshakes, buffered bursts."""
    rng = random.Random(len(actions))
    step, seq, values, events = cfg.accel_step_lsb, 0, [0] * cfg.wheels, []
    tick = can_tick if link == "can" else (lambda c, w, s, f: serial_tick(w, s, f))
    for action in actions:
        kind = action[0]
        if kind == "row":
            values = [max(-32000, min(32000, v + action[1] * step // 3)) for v in values]
            events += tick(cfg, values, seq, action[2]) + ticks(1)
            seq += 1
        elif kind == "jump":
            values = [max(-32000, min(32000, v + action[1])) for v in values]
        elif kind == "ticks":
            events += ticks(action[1])
        elif kind == "fault":
            frames = tick(cfg, values, seq, E)
            f = action[1]
            if f == 0 and link == "can":
                events += [("can", cfg.base_id + 2, True, False, 4, frames[-1][5])]
            elif f == 1 and link == "can":
                events += [("can", cfg.base_id + rng.randrange(8), False, True, rng.randrange(16), b"")]
            elif f == 2 and link == "can":
                events += [("can", cfg.base_id + rng.randrange(8), False, False, rng.randrange(9, 16), bytes(8))]
            elif f == 3:  # corrupted
                raw = bytearray(frames[0][-1])
                raw[rng.randrange(len(raw))] ^= 0x04
                events += [frames[0][:-1] + (bytes(raw),)] + frames[1:]
            elif f == 4:  # duplicate of the previous row
                events += tick(cfg, values, (seq - 1) & 0xFFFF, E) * 2
            elif f == 5 and link == "serial":  # wrong wheel count
                events += serial_tick(values + [0] if len(values) < 8 else values[:-1], seq, E)
            else:  # lost frames
                events += frames[:-1]
        elif kind == "stop":
            events += stop(cfg, action[1], link, seq)
        elif kind == "config":
            events += config(cfg, action[1], link, session=rng.randrange(1, 0x10000),
                             **({} if action[2] else {"accel_step": step + 1}))
        elif kind == "restart":
            seq = action[1]
        elif kind == "stale":
            events += tick(cfg, values, (seq - action[1]) & 0xFFFF, E)
        elif kind == "boot":
            events.append(("boot", action[1]))
        elif kind == "control":
            op = {"play": PLAY, "hold": HOLD, "clear": ControlClear(seq)}[action[1]]
            events += control(cfg, op, link)
        elif kind == "queue":  # a refill burst; every `hole`-th row lost
            for k in range(action[1]):
                values = [max(-32000, min(32000, v + rng.randint(-step, step))) for v in values]
                if not action[2] or k % (action[2] + 1):
                    events += tick(cfg, values, seq, E | Q | (L if k == action[1] - 1 and action[2] == 5 else 0))
                seq += 1
        else:
            events.append(("err", action[1]))
    return events + ticks(3)


@settings(deadline=None, max_examples=60, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(ACTIONS, min_size=1, max_size=60), st.sampled_from(["can", "serial"]),
       st.sampled_from([(3, 256), (5, 16), (1, 16), (8, 256)]))
def test_random_hosts_give_identical_traces(drivers, actions, link, shape):
    wheels, rows = shape
    cfg = ReceiverConfig(wheels, 0x120, accel_step_lsb=30, rate_mhz=500_000)
    check(drivers, cfg, build(cfg, actions, link), rows)
