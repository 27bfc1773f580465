"""A streaming session end to end in this process, on real links (pyserial ``loop://``,
python-can ``virtual``) with the loop on a fake clock where a stall must be forced:
the default miss policy (one watchdog period on a real native link, report-only in a dry
run), --realtime undone and not inherited by the simulated base, nothing leaked when
something raises before the loop, a stalled progress display never stalls the stream,
the verdict, and the dry run's pose compared where the stream stopped."""

from __future__ import annotations

import math
import os
import re
import threading
import time
import uuid

import can
import numpy as np
import pytest

import firmware_protocol as fp
from streamer import examples
from streamer.cli.streaming import exit_code
from streamer.errors import DeadlineError
from streamer.loop import Streamer
from streamer.loopstats import summarize
from streamer.verdict import Account, judge, sim_account
from streamer.mission import StreamConfig, load_mission
from streamer.protocols.native import NativeAdapter
from streamer.safestop import StopCause
from streamer.session import (AUTO, LinkOptions, LoopOptions, PlaybackOptions, SessionHooks, run_session,
                              watchdog_rows)

V1 = PlaybackOptions(handshake=False)  # loop:// and a bare virtual bus: no firmware answers
from streamer.sim import SimulatedBase
from streamer.tablebuild import build_table
from streamer.transport import CanTransport
from tests.helpers import run_cli
from tests.loopfakes import FakeClock, FakeTable, RecordingTransport, label_adapter
from tests.tablemaker import circle_table

WAIT_S = 30.0  # bounded waits for other threads on a shared machine (never asserted on)


@pytest.fixture(scope="module")
def table3():
    return build_table(load_mission(examples.path("table3")), rate_hz=1000.0)[0]


def fake_timed(clock: FakeClock, stall_at_sleep: int | None = None, stall_ns: int = 0,
               on_sleep=None) -> type[Streamer]:
    """A Streamer class on ``clock``; the host stalls ``stall_ns`` at one sleep."""
    sleeps = [0]

    def sleep_s(seconds: float) -> None:
        clock.sleep_s(seconds)
        sleeps[0] += 1
        if sleeps[0] == stall_at_sleep:
            clock.stall(stall_ns)
        if on_sleep is not None:
            on_sleep(sleeps[0])

    class FakeTimed(Streamer):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, clock_ns=clock.clock_ns, sleep_s=sleep_s, **kwargs)
    return FakeTimed


# ------------------------------------------------------------------ the miss policy


@pytest.mark.parametrize("rate_hz", [100.0, 150.0, 250.0, 1000.0, 2000.0, 4000.0])
def test_the_default_policy_is_the_rows_of_one_watchdog_period(rate_hz):
    rows = watchdog_rows(rate_hz)
    watchdog_s = fp.WATCHDOG_MS / 1000
    # k skipped rows leave k + 1 periods without a tick: the most that stay within the watchdog
    assert (rows + 1) / rate_hz <= watchdog_s * (1 + 1e-12) < (rows + 2) / rate_hz


def test_a_stall_that_would_trip_the_watchdog_ends_a_real_stream_safely_with_exit_1():
    table = circle_table(rows=200, rate_hz=1000.0, speed_mps=0.5)
    clock = FakeClock()
    session = run_session(table, StreamConfig(rate_hz=1000.0), LinkOptions(serial_url="loop://"),
                          loop=LoopOptions(streamer_class=fake_timed(clock, 100, 25_000_000 + 500_000)),
                          playback=V1)
    res = session.result
    assert session.max_skipped == watchdog_rows(1000.0) == 19
    assert isinstance(res.error, DeadlineError) and res.cause is StopCause.FAULT
    message = str(res.error)
    for needle in ("25 rows in a row", "--realtime", "lower rate", "buffered", "--max-skipped none"):
        assert needle in message, message
    assert res.ramp.count == res.ramp_len > 0 and res.stop_sent  # ramp + STOP frames
    assert res.table.max_run == res.table.skipped == 25  # the run that ended it is reported
    assert "25 rows skipped (longest run 25 rows" in session.verdict.line()
    assert exit_code(session) == 1


def test_max_skipped_none_only_reports_the_stall():
    table = circle_table(rows=200, rate_hz=1000.0, speed_mps=0.5)
    clock = FakeClock()
    session = run_session(table, StreamConfig(rate_hz=1000.0), LinkOptions(serial_url="loop://"),
                          loop=LoopOptions(max_skipped=None,
                                           streamer_class=fake_timed(clock, 100, 25_500_000)),
                          playback=V1)
    assert session.result.error is None and session.result.table.skipped == 25
    assert exit_code(session) == 0
    assert not session.verdict.ok and "25 rows skipped" in session.verdict.line()


def test_a_dry_run_reports_a_stall_instead_of_aborting(table3):
    clock = FakeClock()
    session = run_session(table3, table3.stream, LinkOptions(dry_run=True),
                          loop=LoopOptions(max_skipped=AUTO,
                                           streamer_class=fake_timed(clock, 1000, 40_500_000)))
    assert session.max_skipped is None and session.result.error is None
    assert session.result.table.skipped == 40 and exit_code(session) == 0
    assert session.verdict.line().startswith("verdict        degraded: 40 rows skipped")


# ------------------------------------------------------------------ realtime


def test_realtime_is_undone_and_the_simulated_base_does_not_inherit_it(table3):
    seen: dict[str, object] = {}
    before = (os.sched_getscheduler(0), os.sched_getaffinity(0))

    class Looking(Streamer):
        def run(self):
            sim = next(t for t in threading.enumerate() if t.name == "simulated-base")
            seen["loop"] = (os.sched_getscheduler(0), os.sched_getaffinity(0))
            seen["sim"] = (os.sched_getscheduler(sim.native_id), os.sched_getaffinity(sim.native_id))
            return super().run()

    short = circle_table(rows=300, rate_hz=1000.0)
    session = run_session(short, StreamConfig(rate_hz=1000.0), LinkOptions(dry_run=True),
                          realtime=True, loop=LoopOptions(streamer_class=Looking))
    grants = {g.what.split(" ")[0]: g.ok for g in session.realtime}
    if not (grants.get("SCHED_FIFO") and grants.get("CPU")):
        pytest.skip("this host does not grant SCHED_FIFO and a CPU pin")
    assert seen["loop"][0] == os.SCHED_FIFO and len(seen["loop"][1]) == 1
    assert seen["sim"] == before  # started before the request: normal policy, every CPU
    assert (os.sched_getscheduler(0), os.sched_getaffinity(0)) == before  # undone after


# ------------------------------------------------------------------ nothing leaks


def test_an_error_before_the_loop_leaks_no_bus_and_no_thread(table3):
    from can.interfaces.virtual import channels

    class Broken(Streamer):
        def __init__(self, *args, **kwargs):
            raise RuntimeError("a bug while precomputing")

    open_channels = set(channels)
    with pytest.raises(RuntimeError, match="precomputing"):
        run_session(table3, table3.stream, LinkOptions(dry_run=True),
                    loop=LoopOptions(streamer_class=Broken))
    assert set(channels) == open_channels  # the transport's and the simulated base's buses
    assert not [t for t in threading.enumerate() if t.name in ("simulated-base", "sent-log")]


# ------------------------------------------------------------------ progress


def test_a_progress_display_that_blocks_never_stalls_the_stream():
    entered, release = threading.Event(), threading.Event()
    calls: list[str] = []

    def show(row, rows, recent):
        calls.append(threading.current_thread().name)
        entered.set()
        release.wait(WAIT_S)  # a terminal that stopped draining

    def wait_for_display(n_sleep: int) -> None:
        if n_sleep == 200:
            entered.wait(WAIT_S)  # the loop waits here until the display is blocked

    table = circle_table(rows=1000, rate_hz=1000.0)
    clock = FakeClock()
    try:
        session = run_session(table, StreamConfig(rate_hz=1000.0),
                              LinkOptions(interface="virtual", channel=uuid.uuid4().hex),
                              hooks=SessionHooks(progress=show), playback=V1,
                              loop=LoopOptions(streamer_class=fake_timed(clock, on_sleep=wait_for_display)))
        still_blocked = not release.is_set()
    finally:
        release.set()
    assert entered.is_set() and still_blocked and calls[0] == "progress"
    assert session.result.table.count == 1000 and session.result.stop_sent


# ------------------------------------------------------------------ verdict


def stats_of(stall_ns: int = 0, load: float | None = 0.2):
    clock = FakeClock()
    transport = RecordingTransport(clock, stalls={50: stall_ns} if stall_ns else {}).open()
    result = Streamer(transport, label_adapter(200), rate_hz=1000.0, max_wheel_accel_radps2=400.0,
                      clock_ns=clock.clock_ns, sleep_s=clock.sleep_s).run()
    return summarize(result, load)


def confirmed(rows: int = 200) -> Account:
    return Account("firmware", rows, applied=rows)


def verdict(stats, account=None, code=0, failure=None, **kw):
    return judge(stats, account or confirmed(stats.rows), code=code, failure=failure, **kw)


def test_verdict_ok_only_when_the_firmware_confirmed_every_row():
    v = verdict(stats_of())
    assert v.ok and v.line().startswith("verdict        ok: the firmware confirmed every row "
                                        "applied (200 of 200)")
    # one row short, a hole, nothing that confirms: degraded, each named
    short = verdict(stats_of(), Account("firmware", 200, applied=199))
    assert short.word == "degraded" and "the firmware applied 199 of the 200 rows" in short.line()
    held = verdict(stats_of(), Account("firmware", 200, applied=200, problems=("1 rows held (holes)",)))
    assert held.word == "degraded" and "1 rows held" in held.line()
    none = verdict(stats_of(), Account("", 200, unconfirmed="no handshake (--no-handshake)"))
    assert none.word == "degraded" and "unconfirmed: no handshake" in none.line()


def test_verdict_failed_whenever_the_exit_code_is_not_0():
    for code in (1, 130, 143):
        v = verdict(stats_of(), code=code, failure="the firmware went silent")
        assert v.word == "failed" and not v.ok
        assert v.line().startswith(f"verdict        failed (exit {code}): the firmware went silent")


def test_verdict_names_skipped_rows_with_the_longest_run_and_the_host_remedies():
    # row 50's send returns 12.5 periods after its deadline; the next tick may leave half a
    # period after that, on row 63's deadline: rows 51..62, 12 in a row, are skipped
    stats = stats_of(stall_ns=12_500_000)
    v = verdict(stats)
    assert not v.ok and stats.skipped_rows == 12
    assert "12 rows skipped (longest run 12 rows, 12 ms)" in v.line()
    assert v.suggestions[0] == "--realtime" and any("buffered" in s for s in v.suggestions)
    assert "--realtime" not in verdict(stats, realtime=True).suggestions  # already on


def test_verdict_names_a_high_bus_load_and_a_faster_link():
    # 5 wheels at 2 kHz on a 1 Mbit/s bus: two setpoint frames and a SYNC per tick
    table = FakeTable(np.zeros((10, 5)), 2000.0)
    load = NativeAdapter(table, "can", StreamConfig(rate_hz=2000.0)).bus_load(1_000_000)
    assert load > 0.5
    v = verdict(stats_of(load=load), link_fix="a higher bit rate (--bitrate 1000000)")
    assert not v.ok and re.search(r"bus load \d+ % \(above 50 %\)", v.line())
    assert v.suggestions == ("a higher bit rate (--bitrate 1000000)", "a lower rate (--rate)")
    assert verdict(stats_of(load=0.5)).ok  # at the limit is fine


def test_verdict_names_watchdog_trips_of_the_simulated_firmware(table3):
    channel = f"wd-{uuid.uuid4().hex}"
    sim = SimulatedBase(table3, channel).start()
    bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    try:
        frames = fp.encode_can_ticks(table3.payload_lsb()[:60], 0, int(fp.Flag.ENABLE))
        for r in range(frames.rows):
            stamp = 1000.0 + r * 1e-3 + (0.03 if r >= 30 else 0.0)  # a 30 ms hole at row 30
            for arbitration_id, data in frames.tick(r):
                bus.send(can.Message(arbitration_id=arbitration_id, data=data,
                                     is_extended_id=False, timestamp=stamp))
        bus.send(can.Message(arbitration_id=fp.DEFAULT_BASE_ID + 3, data=b"\x00",
                             is_extended_id=False, timestamp=stamp + 1e-3))
    finally:
        bus.shutdown()
    report = sim.finish(stop_row=59)
    v = verdict(stats_of(), sim_account(report, 60), sim=report)
    assert report.watchdog_trips == 1
    assert "1 simulated firmware watchdog trip" in v.line() and "--realtime" in v.suggestions


def test_the_cli_verdict_agrees_with_its_own_report(tmp_path):
    table = tmp_path / "t.npz"
    assert run_cli("plan", examples.path("table2"), "-o", table).returncode == 0
    proc = run_cli("stream", table, "--dry-run", "--quiet")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    skipped = int(re.search(r"\((\d+) skipped", out).group(1))
    trips = int(re.search(r"watchdog trips (\d+)", out).group(1))
    load = float(re.search(r"bus load\s+([0-9.]+) %", out).group(1))
    line = next(x for x in out.splitlines() if x.startswith("verdict"))
    applied = int(re.search(r"sim buffer     played on its own clock: (\d+) rows", out).group(1))
    rows = int(re.search(r"rows sent +\d+ / (\d+)", out).group(1))
    degraded = skipped > 0 or trips > 0 or load > 50 or applied != rows
    assert line.startswith("verdict        degraded" if degraded else "verdict        ok"), out


# ------------------------------------------------------------------ pose where it stopped


def test_the_dry_run_compares_the_pose_at_the_row_where_it_stopped(table3):
    channel = f"stop-{uuid.uuid4().hex}"
    clock = FakeClock()
    with CanTransport(interface="virtual", channel=channel) as transport:
        sim = SimulatedBase(table3, channel, base_id=table3.stream.base_id).start()
        streamer = Streamer(transport, NativeAdapter(table3, "can", table3.stream),
                            rate_hz=1000.0, max_wheel_accel_radps2=400.0,
                            clock_ns=clock.clock_ns, sleep_s=clock.sleep_s)
        original = transport._send_tick

        def send(frames):
            original(frames)
            if transport.ticks_sent == 3000:
                streamer.request_stop(StopCause.OPERATOR_ABORT)
        transport._send_tick = send
        result = streamer.run()
        report = sim.finish(stop_row=result.table.last_index)
    assert result.table.last_index == 3000 and report.stop_row == 3000
    assert report.planned_pose == (table3.x_m[3000], table3.y_m[3000], table3.theta_rad[3000])
    assert report.pose_error_mm < 1.0  # against the end of the plan it is metres off
    end_mm = 1000 * math.hypot(report.final_pose[0] - table3.x_m[-1],
                               report.final_pose[1] - table3.y_m[-1])
    assert end_mm > 1000.0
