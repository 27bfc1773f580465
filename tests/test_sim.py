"""The simulated base: real codec and latch on the far side of a python-can virtual
bus, units converted back from controller units, watchdog on arrival stamps,
trapezoid pose integration."""

from __future__ import annotations

import dataclasses
import uuid

import can
import numpy as np
import pytest

import firmware_protocol as fp
from streamer import examples
from streamer.loop import Streamer
from streamer.mission import load_mission
from streamer.protocols.native import NativeAdapter
from streamer.safestop import StopCause
from streamer.sim import SimulatedBase, integrate_applied
from streamer.tablebuild import build_table
from streamer.transport import CanTransport
from tests.loopfakes import FakeClock


@pytest.fixture(scope="module")
def table3():
    table, _ = build_table(load_mission(examples.path("table3")), rate_hz=1000.0)
    return table


def geared_table(table3, gear_ratio: float, directions: tuple[int, ...]):
    robot = dataclasses.replace(table3.robot, gear_ratio=gear_ratio, directions=directions)
    stream = dataclasses.replace(table3.stream, scale_radps_per_lsb=0.05)
    return dataclasses.replace(table3, robot=robot, stream=stream, scale_radps_per_lsb=0.05)


def stream_to_sim(table, *, stop_after_row: int | None = None):
    """The real loop and native adapter on a virtual bus, paced by a fake clock (no waiting)."""
    channel = f"sim-{uuid.uuid4().hex}"
    clock = FakeClock()
    with CanTransport(interface="virtual", channel=channel) as transport:
        sim = SimulatedBase(table, channel, base_id=table.stream.base_id, paced=False).start()
        adapter = NativeAdapter(table, "can", table.stream)
        streamer = Streamer(transport, adapter, rate_hz=table.rate_hz,
                            max_wheel_accel_radps2=table.robot.max_wheel_accel_radps2,
                            clock_ns=clock.clock_ns, sleep_s=clock.sleep_s)
        if stop_after_row is not None:
            original = transport._send_tick

            def send(frames):
                original(frames)
                if transport.ticks_sent + 1 == stop_after_row:
                    streamer.request_stop(StopCause.OPERATOR_ABORT)
            transport._send_tick = send
        result = streamer.run()
        return result, sim.finish()


def test_table3_through_the_real_codec_lands_within_a_millimetre(table3):
    result, report = stream_to_sim(table3)
    assert result.error is None
    assert report.ticks_applied == table3.rows + result.ramp_len
    assert report.frames_received == result.frames_sent
    assert (report.crc_errors, report.seq_gaps, report.rejected_frames) == (0, 0, 0)
    assert report.stop_count == 3 and report.stop_reason == fp.StopReason.END_OF_TABLE
    assert report.pose_error_mm < 1.0 and report.heading_error_deg < 0.05


@pytest.mark.parametrize("gear_ratio, directions", [(3.0, (-1, 1, -1)), (0.5, (1, -1, 1))])
def test_controller_units_are_converted_back(table3, gear_ratio, directions):
    table = geared_table(table3, gear_ratio, directions)
    assert not np.array_equal(table.payload_lsb(), table3.payload_lsb())
    _, report = stream_to_sim(table)
    assert report.pose_error_mm < 1.0


def test_operator_abort_stops_the_base_short_of_the_plan(table3):
    result, report = stream_to_sim(table3, stop_after_row=3000)
    assert result.cause is StopCause.OPERATOR_ABORT
    assert report.stop_reason == fp.StopReason.OPERATOR_ABORT
    assert report.ticks_applied == 3000 + result.ramp_len
    assert report.pose_error_mm > 100.0  # it did not go on to the end


@pytest.mark.parametrize("row", [2000, 5000, 8000])
def test_trapezoid_integration_is_second_order_where_rectangles_are_not(table3, row):
    from streamer.kinematics import controller_radps
    from tests.tablemaker import integrate_pose
    exact_lsb = controller_radps(table3.wheel_radps, table3.robot) / table3.scale_radps_per_lsb
    x, y, _ = integrate_applied(table3, np.arange(row + 1), exact_lsb[:row + 1])
    trapezoid_mm = 1000 * np.hypot(x - table3.x_m[row], y - table3.y_m[row])
    start = (table3.x_m[0], table3.y_m[0], table3.theta_rad[0])
    zoh = integrate_pose(table3.kinematics, table3.wheel_radps[:row], table3.period_s, start)[-1]
    rectangle_mm = 1000 * np.hypot(zoh[0] - table3.x_m[row], zoh[1] - table3.y_m[row])
    assert trapezoid_mm < 0.01 < 0.2 < rectangle_mm  # O(dt^2) against O(dt) mid-path


def send_ticks(bus, table, rows, t0_s: float, stamps_s):
    frames = fp.encode_can_ticks(table.payload_lsb()[rows], int(rows[0]),
                                 int(fp.Flag.ENABLE), base_id=table.stream.base_id)
    for r, stamp in zip(range(frames.rows), stamps_s):
        for arbitration_id, data in frames.tick(r):
            bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False,
                                 timestamp=t0_s + stamp))


def test_watchdog_trips_on_a_silence_longer_than_watchdog_ms(table3):
    channel = f"wd-{uuid.uuid4().hex}"
    sim = SimulatedBase(table3, channel).start()
    bus = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
    try:
        stamps = np.arange(100) * 1e-3
        stamps[50:] += (fp.WATCHDOG_MS + 5) * 1e-3  # a 25 ms hole between row 49 and row 50
        send_ticks(bus, table3, np.arange(100), 1000.0, stamps)
        bus.send(can.Message(arbitration_id=table3.stream.base_id + 3, data=b"\x00",
                             is_extended_id=False, timestamp=1000.0 + stamps[-1] + 1e-3))
    finally:
        bus.shutdown()
    report = sim.finish()
    assert report.watchdog_trips == 1 and report.ticks_applied == 100


def test_corrupted_sync_is_counted_not_applied(table3):
    channel = f"crc-{uuid.uuid4().hex}"
    sim = SimulatedBase(table3, channel).start()
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        frames = fp.encode_can_ticks(table3.payload_lsb()[:10], 0, int(fp.Flag.ENABLE))
        for r in range(10):
            for arbitration_id, data in frames.tick(r):
                if r == 4 and arbitration_id == fp.DEFAULT_BASE_ID + 2:
                    data = data[:3] + bytes([data[3] ^ 0xFF])
                bus.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))
    finally:
        bus.shutdown()
    report = sim.finish()
    assert report.crc_errors == 1 and report.ticks_applied == 9 and report.seq_gaps == 1


def _exact_lsb(table):
    from streamer.kinematics import controller_radps
    return controller_radps(table.wheel_radps, table.robot) / table.scale_radps_per_lsb


def _planned_error_mm(table, pose) -> float:
    return 1000.0 * np.hypot(pose[0] - table.x_m[-1], pose[1] - table.y_m[-1])


def test_real_time_pose_of_on_time_arrivals_matches_the_plan(table3):
    from streamer.sim import integrate_held
    arrival_s = 100.0 + np.arange(table3.rows) * table3.period_s
    pose = integrate_held(table3, arrival_s, _exact_lsb(table3))
    assert _planned_error_mm(table3, pose) < 1.0  # rest to rest: the hold's O(dt) terms cancel


def test_real_time_pose_shows_a_host_stall_that_the_watchdog_caught(table3):
    from streamer.sim import integrate_held
    # a 200 ms stall at row 3000: the rows in between were skipped (never arrived), the base
    # held row 2999 for the 20 ms watchdog, then stood still for 180 ms, then went on
    rows = np.r_[0:3000, 3200:table3.rows]
    arrival_s = 100.0 + rows * table3.period_s
    pose = integrate_held(table3, arrival_s, _exact_lsb(table3)[rows])
    speed_mps = float(np.hypot(table3.vx_mps[3000], table3.vy_mps[3000]))
    lost_mm = 1000.0 * speed_mps * (0.200 - fp.WATCHDOG_MS * 1e-3)
    assert _planned_error_mm(table3, pose) == pytest.approx(lost_mm, rel=0.1)
    # the commanded pose (seq time) carries the same rows to the plan: skipping is not an error there
    commanded = integrate_applied(table3, rows, _exact_lsb(table3)[rows])
    assert _planned_error_mm(table3, commanded) < 1.0

