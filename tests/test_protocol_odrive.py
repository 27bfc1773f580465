"""ODrive CANSimple adapter, checked against ODrive's own published DBC.

Every frame is decoded with ``tests/data/odrive-cansimple.dbc`` (ODrive's file,
see tests/data/README.md) through cantools, after masking the id with 0x1F (the
DBC's ids are the command ids of node 0): the table's speeds in turns/s at the
motor, torque feed-forward 0, the axis states and controller mode at the start,
zero velocity and IDLE at the end; then the same through the real loop on the
python-can virtual bus, and the bus-load refusal through the real command line.
"""

from __future__ import annotations

import math

from tests.tools_support import TEST_EXTRAS_FIX, require_module  # noqa: E402
require_module("cantools", TEST_EXTRAS_FIX)  # else the module skips naming the fix (CI: fails)
import cantools  # noqa: E402
import numpy as np
import pytest

from streamer.errors import InputError
from streamer.safestop import StopCause
from tests import controller_support as cs
from tests.helpers import assert_bad_input, run_cli

DBC = cantools.database.load_file(str(cs.DATA / "odrive-cansimple.dbc"))
IDLE, CLOSED_LOOP = 1, 8          # ODrive AxisState values
VELOCITY_CONTROL, PASSTHROUGH = 2, 1


def decode(msg) -> tuple[int, str, dict]:
    """(node id, DBC message name, signals) of one frame, decoded by cantools."""
    assert not msg.is_extended_id and msg.dlc == 8
    message = DBC.get_message_by_frame_id(msg.arbitration_id & 0x1F)
    return msg.arbitration_id >> 5, message.name, message.decode(bytes(msg.data))


def expected_turns_per_s(tbl, wheel_radps):
    robot = tbl.robot
    motor = np.asarray(wheel_radps) * robot.gear_ratio * np.asarray(robot.directions)
    return (motor / (2 * math.pi)).astype(np.float32)


@pytest.mark.parametrize("robot_kw", [
    {}, {"gear_ratio": 12.5}, {"gear_ratio": 3.0, "directions": [1, -1, -1, 1]},
    {"kind": "omni3", "directions": [-1, 1, 1]},
], ids=["plain", "geared", "reversed", "omni3"])
def test_table_ticks_decode_with_odrives_dbc_to_the_tables_speeds(robot_kw):
    tbl = cs.table(rows=50, **robot_kw)
    adapter = cs.adapter("odrive", tbl)
    ticks = adapter.table_ticks()
    assert len(ticks) == tbl.rows
    want = expected_turns_per_s(tbl, tbl.wheel_radps)
    for row, tick in enumerate(ticks):
        decoded = [decode(msg) for msg in tick]
        assert [node for node, _, _ in decoded] == list(range(tbl.n_wheels))
        assert {name for _, name, _ in decoded} == {"Set_Input_Vel"}
        vel = np.array([sig["Input_Vel"] for _, _, sig in decoded], dtype=np.float32)
        np.testing.assert_array_equal(vel, want[row])
        assert all(sig["Input_Torque_FF"] == 0.0 for _, _, sig in decoded)
    assert np.abs(want).max() > 0.5  # the table really moves every axis


def test_node_ids_from_the_mission_go_into_the_arbitration_ids():
    tbl = cs.table(rows=5)
    adapter = cs.adapter("odrive", tbl, node_ids=(7, 3, 63, 0))
    tick = adapter.table_ticks()[2]
    assert [decode(m)[0] for m in tick] == [7, 3, 63, 0]
    assert [m.arbitration_id for m in tick] == [7 << 5 | 13, 3 << 5 | 13, 63 << 5 | 13, 13]


def test_wrong_number_of_node_ids_is_bad_input_naming_the_key():
    with pytest.raises(InputError) as err:
        cs.adapter("odrive", cs.table(rows=5), node_ids=(0, 1, 2))
    assert "stream.odrive.node_ids" in str(err.value) and "4 wheels" in str(err.value)


def test_serial_transport_is_refused():
    from streamer.mission import StreamConfig
    from streamer.protocols.odrive import OdriveAdapter
    with pytest.raises(InputError, match="runs on can"):
        OdriveAdapter(cs.table(rows=5), "serial", StreamConfig(protocol="odrive"))


def signals_of(ticks, name):
    return [(node, sig) for tick in ticks for node, n, sig in map(decode, tick) if n == name]


@pytest.mark.parametrize("start_state,set_mode", [("closed_loop", True), ("closed_loop", False),
                                                  ("none", True)])
def test_start_sets_velocity_mode_then_closed_loop_then_waits(start_state, set_mode):
    tbl = cs.table(rows=5)
    adapter = cs.adapter("odrive", tbl, start_state=start_state, set_controller_mode=set_mode,
                         state_delay_s=0.01)
    start = adapter.start_ticks()
    names = [[decode(m)[1] for m in tick] for tick in start]
    expected = []
    if set_mode:
        expected.append(["Set_Controller_Mode"] * 4)
    expected.append(["Set_Input_Vel"] * 4)
    if start_state == "closed_loop":
        expected.append(["Set_Axis_State"] * 4)
    expected += [["Set_Input_Vel"] * 4] * 10  # 0.01 s at 1 kHz
    assert names == expected
    for _, sig in signals_of(start, "Set_Controller_Mode"):
        assert (sig["Control_Mode"], sig["Input_Mode"]) == (VELOCITY_CONTROL, PASSTHROUGH)
    for _, sig in signals_of(start, "Set_Axis_State"):
        assert sig["Axis_Requested_State"] == CLOSED_LOOP
    assert all(sig["Input_Vel"] == 0.0 for _, sig in signals_of(start, "Set_Input_Vel"))


@pytest.mark.parametrize("end_state", ["idle", "none"])
def test_stop_is_zero_velocity_then_idle_in_the_first_tick(end_state):
    adapter = cs.adapter("odrive", cs.table(rows=5), end_state=end_state)
    stop = adapter.stop_ticks(StopCause.OPERATOR_ABORT, 3, 10)
    assert len(stop) >= 2 and all(tick == stop[0] for tick in stop)
    first = [decode(m) for m in stop[0]]
    assert [(node, name) for node, name, _ in first[:4]] == [(i, "Set_Input_Vel") for i in range(4)]
    assert all(sig["Input_Vel"] == 0.0 for _, _, sig in first[:4])
    idle = [(node, sig["Axis_Requested_State"]) for node, name, sig in first if name == "Set_Axis_State"]
    assert idle == ([(i, IDLE) for i in range(4)] if end_state == "idle" else [])


def test_stream_on_the_virtual_bus_start_table_ramp_stop_in_order():
    tbl = cs.table(rows=40)
    adapter = cs.adapter("odrive", tbl)
    result, frames = cs.stream_virtual(adapter)
    assert result.error is None and result.cause is StopCause.END_OF_TABLE and result.stop_sent
    decoded = [decode(m) for m in frames]
    names = [name for _, name, _ in decoded]
    first_vel = names.index("Set_Input_Vel")
    assert names[:first_vel] == ["Set_Controller_Mode"] * 4
    vel = np.array([sig["Input_Vel"] for _, name, sig in decoded if name == "Set_Input_Vel"],
                   dtype=np.float32).reshape(-1, 4)
    settle = 1 + adapter.ticks_for(adapter.config.state_delay_s)
    played = vel[settle:settle + tbl.rows]
    np.testing.assert_array_equal(played, expected_turns_per_s(tbl, tbl.wheel_radps))
    ramp = vel[settle + tbl.rows:settle + tbl.rows + result.ramp_len]
    assert np.all(np.abs(ramp[1:]) <= np.abs(ramp[:-1]) + 1e-6) and np.all(ramp[-1] == 0)
    states = [sig["Axis_Requested_State"] for _, name, sig in decoded if name == "Set_Axis_State"]
    assert states[:4] == [CLOSED_LOOP] * 4 and states[4:] == [IDLE] * 4 * len(adapter.stop_ticks(
        StopCause.END_OF_TABLE, tbl.rows - 1, result.ramp_len))
    assert np.all(vel[-1] == 0)


# ---------------------------------------------------------------- bus load

STANDARD_8_BYTE_FRAME_BITS = 135  # 11-bit id, 8 bytes: 47 + 64 + 24 worst-case stuff bits


@pytest.mark.parametrize("bitrate,expected", [(250_000, 2.3976), (1_000_000, 0.59940)])
def test_bus_load_of_four_axes_at_1khz(bitrate, expected):
    adapter = cs.adapter("odrive", cs.table(rows=5))
    # 4 Set_Input_Vel per tick at 1 kHz + 4 heartbeats at 10 Hz + 4 encoder estimates at 100 Hz
    frames_per_s = 4 * 1000 + 4 * 10 + 4 * 100
    assert adapter.bus_load(bitrate) == pytest.approx(
        frames_per_s * STANDARD_8_BYTE_FRAME_BITS / bitrate) == pytest.approx(expected, rel=1e-4)
    assert adapter.bus_load(None) == adapter.bus_load(250_000)  # ODrive's factory default


MISSION = """
[robot]
kind = "omni4"
wheel_radius = 0.05
base_radius = 0.2
max_wheel_speed = 60
max_wheel_accel = 400
[stream]
rate_hz = 1000
protocol = "odrive"
{odrive}
[[waypoints]]
x = 0
y = 0
v = 0
heading = 0
[[waypoints]]
x = 0.05
y = 0
v = 0.25
heading = 0
"""


# highest rate that fits: (bit rate - feedback 59400 bit/s) / 540 bits per tick of 4 frames
@pytest.mark.parametrize("bitrate_args,needles", [
    ((), ["239.8 %", "250000 bit/s", "[stream.odrive] bitrate", "at most 352 Hz", "--bitrate 1000000"]),
    (("--bitrate", "500000"), ["119.9 %", "500000 bit/s", "--bitrate", "at most 815 Hz"]),
])
def test_cli_refuses_a_stream_that_does_not_fit_the_bus(tmp_path, bitrate_args, needles):
    path = tmp_path / "odrive.toml"
    path.write_text(MISSION.format(odrive=""))
    proc = run_cli("stream", path, "--interface", "virtual", "--channel", cs.channel_name(),
                   *bitrate_args)
    assert_bad_input(proc, "protocol odrive", "4 wheels at 1000 Hz", *needles)


def test_cli_streams_odrive_when_the_bus_is_fast_enough(tmp_path):
    path = tmp_path / "odrive.toml"
    path.write_text(MISSION.format(odrive="[stream.odrive]\nbitrate = 1000000\n"))
    proc = run_cli("stream", path, "--interface", "virtual", "--channel", cs.channel_name())
    assert proc.returncode == 0, proc.stderr
    assert "bus load       59.9 %" in proc.stdout


# ---------------------------------------------------------------- feedback (read back)

def encoder_estimates(node: int, vel_turns_per_s: float):
    import can
    frame = DBC.get_message_by_name("Get_Encoder_Estimates")
    data = frame.encode({"Pos_Estimate": 0.0, "Vel_Estimate": vel_turns_per_s})
    return can.Message(arbitration_id=node << 5 | frame.frame_id, data=data, is_extended_id=False)


def heartbeat(node: int, axis_error: int, axis_state: int):
    import can
    frame = DBC.get_message_by_name("Heartbeat")
    data = frame.encode({"Axis_Error": axis_error, "Axis_State": axis_state})
    return can.Message(arbitration_id=node << 5 | frame.frame_id, data=data, is_extended_id=False)


LAG_TURNS_PER_S = 0.25


def lagging_odrive(msg):
    """Replies to each Set_Input_Vel with an estimate LAG_TURNS_PER_S below it (frames built
    with the DBC); node 2 also reports an axis error in its heartbeat."""
    node, name, sig = decode(msg)
    if name != "Set_Input_Vel":
        return []
    replies = [encoder_estimates(node, sig["Input_Vel"] - LAG_TURNS_PER_S)]
    if node == 2:
        replies.append(heartbeat(node, 0x800, CLOSED_LOOP))
    return replies


def test_the_feedback_report_has_the_error_and_the_axis_errors_from_odrive_frames():
    # a base at rest: every command is 0, so each estimate's error is exactly -LAG, whatever
    # command it is compared with (the responder thread may answer a tick late)
    from tests.tablemaker import circle_table
    tbl = circle_table(rows=60, rate_hz=1000.0, speed_mps=0.0,
                       robot_config=cs.robot(gear_ratio=2.0, directions=[1, -1, 1, 1]))
    channel = cs.channel_name()
    odrive = cs.Responder(channel, lagging_odrive)
    try:
        session = cs.run_session_virtual(tbl, "odrive", channel, bitrate=1_000_000)
    finally:
        odrive.close()
    feedback = session.feedback
    wheels = feedback.report.wheels
    assert session.result.error is None
    assert all(0 < w.samples <= session.result.frames_sent // 4 for w in wheels)
    lag_radps = LAG_TURNS_PER_S * 2 * math.pi / 2.0  # at the wheel: / gear ratio
    np.testing.assert_allclose([w.rms_radps for w in wheels], lag_radps, rtol=1e-6)
    np.testing.assert_allclose([w.max_radps for w in wheels], lag_radps, rtol=1e-6)
    assert feedback.faults == ("wheel 2: ODrive node 2: axis error 0x00000800, state 8",)
    lines = feedback.lines()
    assert lines[0].startswith("feedback       ") and "odrive Get_Encoder_Estimates" in lines[0]
    assert lines[1].startswith("  wheel 0      rms 0.785, max 0.785")
    assert "controller     wheel 2: ODrive node 2: axis error 0x00000800, state 8" in lines


def test_with_the_estimates_off_nothing_is_read_back():
    channel = cs.channel_name()
    session = cs.run_session_virtual(cs.table(rows=10), "odrive", channel, bitrate=1_000_000,
                                     encoder_rate_hz=0.0)
    assert session.feedback is None


def test_cli_says_no_estimate_arrived(tmp_path):
    path = tmp_path / "odrive.toml"
    # listen = true is still accepted (older missions); the estimates are read by default
    path.write_text(MISSION.format(odrive="[stream.odrive]\nbitrate = 1000000\nlisten = true\n"))
    proc = run_cli("stream", path, "--interface", "virtual", "--channel", cs.channel_name())
    assert proc.returncode == 0, proc.stderr
    # nothing answers on this virtual channel: the report says so instead of inventing errors
    assert ("feedback       none received from odrive Get_Encoder_Estimates (is the controllers' "
            "feedback enabled?") in proc.stdout
    proc = run_cli("stream", path, "--interface", "virtual", "--channel", cs.channel_name(),
                   "--no-feedback")
    assert proc.returncode == 0 and "feedback" not in proc.stdout, proc.stdout
