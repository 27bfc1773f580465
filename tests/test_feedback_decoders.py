"""Feedback decoders against frames built by each project's own tools.

* native FEEDBACK: the protocol's generated DBC through cantools (CAN), and the firmware-side
  encoder of ``firmware_protocol`` (serial);
* ODrive ``Get_Encoder_Estimates``: ODrive's published DBC (tests/data) through cantools;
* VESC ``CAN_PACKET_STATUS``: pyvesc's message codec (big-endian fields, its scale handling) with
  the layout of the VESC firmware's comm_can.c (pyvesc speaks the UART protocol and has no CAN
  STATUS message of its own), and a byte vector written by hand from that layout;
* CiA 402 0x606C by TPDO: a ``canopen.LocalNode`` playing the drive (tests/data EDS: TPDO1 maps
  statusword then 0x606C) transmits its TPDO through canopen's PDO machinery.
"""

from __future__ import annotations

import math

import pytest

from tests.tools_support import TEST_EXTRAS_FIX, require_module

cantools = require_module("cantools", TEST_EXTRAS_FIX)
canopen = require_module("canopen", TEST_EXTRAS_FIX)
pyvesc_base = require_module("pyvesc.messages.base", TEST_EXTRAS_FIX)

import firmware_protocol as fp  # noqa: E402
from streamer.feedback import decoders  # noqa: E402
from streamer.feedback.readers import (Cia402Reader, NativeCanReader, OdriveReader,  # noqa: E402
                                       VescReader, native_message_speeds)
from streamer.feedback.units import (cia402_conversion, native_conversion,  # noqa: E402
                                     odrive_conversion, vesc_conversion)
from tests import controller_support as cs  # noqa: E402

REPO_DBC = cs.DATA.parent.parent / "firmware_protocol" / "omnistream.dbc"
ODRIVE_DBC = cs.DATA / "odrive-cansimple.dbc"
EDS = str(cs.DATA / "cia402_velocity_drive.eds")
GEAR, DIRECTIONS = 19.2, (1, -1, 1, -1)


# ----------------------------------------------------------------- native

def test_native_can_feedback_built_by_the_protocols_dbc():
    db = cantools.database.load_file(str(REPO_DBC))
    banks = {"FEEDBACK_0_3": [1.25, -3.5, 0.0, 7.77], "FEEDBACK_4_7": [-0.01, 2.0, 0.5, -8.0]}
    reader = NativeCanReader(native_conversion(0.01, GEAR, DIRECTIONS * 2), base_id=0x100)
    for name, motor_radps in banks.items():
        message = db.get_message_by_name(name)
        data = message.encode({f"wheel{i + (4 if name.endswith('7') else 0)}": v
                               for i, v in enumerate(motor_radps)})
        first, wheels = reader(message.frame_id, data)
        assert first == (0 if name == "FEEDBACK_0_3" else 4)
        want = [v / (GEAR * d) for v, d in zip(motor_radps, (DIRECTIONS * 2)[first:])]
        assert wheels == pytest.approx(want, abs=1e-12)


def test_native_can_other_ids_and_wrong_lengths_are_not_feedback():
    reader = NativeCanReader(native_conversion(0.01, 1.0, (1, 1, 1)), base_id=0x200)
    (ident, data), = fp.encode_can_feedback([100, -200, 300], base_id=0x200)
    assert reader(ident, data) == (0, pytest.approx((1.0, -2.0, 3.0)))
    assert reader(ident, data[:7]) is None          # a FEEDBACK id, but not 8 bytes
    assert reader(ident + 0x100, data) is None      # another block
    assert reader(ident, data, True) is None        # an extended id
    setpoint, *_ = fp.encode_can_tick([1, 2, 3], 0, 0, base_id=0x200)
    assert reader(*setpoint) is None
    (bank2, data2), = fp.encode_can_feedback([0] * 4 + [5, 6], base_id=0x200)[1:]
    assert reader(bank2, data2) is None             # wheels 4..7 of a 3-wheel robot


def test_native_serial_feedback():
    frame = fp.encode_serial_feedback(77, [150, -25, 0, 3276])
    got = decoders.decode_native_serial(frame[1:-1])  # as received: without the 0x00 delimiters
    assert got == decoders.NativeFeedback(0, (150, -25, 0, 3276))
    conversion = native_conversion(0.02, 2.0, (1, -1, 1, 1))
    message = fp.decode_serial_frame(frame[1:-1])
    assert native_message_speeds(message, conversion) == (0, pytest.approx((1.5, 0.25, 0.0, 32.76)))
    setpoint = fp.encode_serial_setpoint(1, 0, [1, 2, 3, 4])
    assert decoders.decode_native_serial(setpoint[1:-1]) is None
    corrupted = bytearray(frame[1:-1])
    corrupted[3] ^= 0x40
    assert decoders.decode_native_serial(bytes(corrupted)) is None


# ----------------------------------------------------------------- ODrive

@pytest.mark.parametrize("node_id", [0, 5, 63])
def test_odrive_encoder_estimates_built_by_odrives_dbc(node_id):
    db = cantools.database.load_file(str(ODRIVE_DBC))
    message = db.get_message_by_name("Get_Encoder_Estimates")
    data = message.encode({"Pos_Estimate": 12.5, "Vel_Estimate": -3.25})
    ident = node_id << 5 | message.frame_id  # the DBC's ids are the commands of node 0
    got = decoders.decode_odrive_estimates(ident, data)
    assert got == decoders.OdriveEstimates(node_id, 12.5, -3.25)
    nodes = (node_id, (node_id + 1) % 64, (node_id + 2) % 64, (node_id + 3) % 64)
    reader = OdriveReader(odrive_conversion(GEAR, DIRECTIONS), nodes)
    # -3.25 turns/s at the motor of wheel 0 (direction +1): -3.25 x 2 pi / 19.2 rad/s at the wheel
    assert reader(ident, data) == (0, (pytest.approx(-3.25 * 2 * math.pi / GEAR, rel=1e-12),))


def test_odrive_other_commands_and_nodes_are_not_estimates():
    db = cantools.database.load_file(str(ODRIVE_DBC))
    heartbeat = db.get_message_by_name("Heartbeat")
    data = heartbeat.encode({name: 0 for name in heartbeat.signal_tree})
    assert decoders.decode_odrive_estimates(3 << 5 | heartbeat.frame_id, data) is None
    estimates = db.get_message_by_name("Get_Encoder_Estimates")
    data = estimates.encode({"Pos_Estimate": 0.0, "Vel_Estimate": 1.0})
    reader = OdriveReader(odrive_conversion(1.0, (1, 1, 1)), (0, 1, 2))
    assert reader(9 << 5 | estimates.frame_id, data) is None   # node 9 drives no wheel
    assert reader(1 << 5 | estimates.frame_id, data, True) is None
    assert reader(1 << 5 | estimates.frame_id, data) == (1, (pytest.approx(2 * math.pi),))


# ----------------------------------------------------------------- VESC

class _CanStatus(metaclass=pyvesc_base.VESCMessage):
    """CAN_PACKET_STATUS as the VESC firmware fills it (comm_can.c: buffer_append_int32 of the
    ERPM, buffer_append_int16 of the total current x 1e1 and of the duty cycle x 1e3); pyvesc's
    codec packs it (its message id byte, which CAN carries in the arbitration id, is dropped)."""

    id = 0xF9  # not a COMM id pyvesc registers; only the fields go on the CAN wire
    fields = [("erpm", "i", 1), ("current", "h", 10), ("duty_cycle", "h", 1000)]


def _vesc_status_payload(erpm: int, current_a: float, duty: float) -> bytes:
    return pyvesc_base.VESCMessage.pack(_CanStatus(erpm, current_a, duty))[1:]


@pytest.mark.parametrize("erpm,current_a,duty", [(12345, 12.3, 0.5), (-70000, -4.5, -0.25),
                                                 (0, 0.0, 0.0), (2**31 - 1, 3276.7, 0.95)])
def test_vesc_status_packed_by_pyvesc(erpm, current_a, duty):
    payload = _vesc_status_payload(erpm, current_a, duty)
    assert len(payload) == 8
    got = decoders.decode_vesc_status(9 << 8 | 42, payload)
    assert got is not None and (got.controller_id, got.erpm) == (42, erpm)
    assert got.current_a == pytest.approx(current_a, abs=0.1)
    assert got.duty == pytest.approx(duty, abs=1e-3)


def test_vesc_status_byte_vector_from_the_firmware_layout():
    # ERPM 12345 = 00 00 30 39, 12.3 A -> 123 = 00 7B, duty 0.5 -> 500 = 01 F4 (big-endian)
    got = decoders.decode_vesc_status(0x0903, bytes.fromhex("00003039007B01F4"))
    assert got == decoders.VescStatus(3, 12345, 12.3, 0.5)
    assert _vesc_status_payload(12345, 12.3, 0.5) == bytes.fromhex("00003039007B01F4")


def test_vesc_reader_converts_erpm_and_ignores_the_rest():
    reader = VescReader(vesc_conversion(7, GEAR, DIRECTIONS), (10, 11, 12, 13))
    payload = _vesc_status_payload(-7000, 1.0, 0.1)
    # -7000 ERPM / 7 pole pairs = -1000 rpm at the motor of wheel 1 (direction -1)
    assert reader(9 << 8 | 11, payload) == (1, (pytest.approx(1000 * 2 * math.pi / 60 / GEAR),))
    assert reader(9 << 8 | 14, payload) is None           # controller 14 drives no wheel
    assert reader(9 << 8 | 11, payload, False) is None    # VESC ids are extended
    assert reader(3 << 8 | 11, payload[:4]) is None       # a SET_RPM, not a STATUS


# ----------------------------------------------------------------- CiA 402

def _capture_network():
    class Capture(canopen.Network):
        def __init__(self) -> None:
            super().__init__()
            self.frames: list[tuple[int, bytes]] = []

        def send_message(self, can_id, data, remote=False):
            self.frames.append((int(can_id), bytes(data)))

    return Capture()


def _drive_tpdo(node_id: int, velocity: int, statusword: int = 0x0637) -> tuple[int, bytes]:
    network = _capture_network()
    node = canopen.LocalNode(node_id, EDS)
    network.add_node(node)
    node.tpdo.read(from_od=True)
    tpdo = node.tpdo[1]
    tpdo["Statusword"].raw = statusword
    tpdo["Velocity actual value"].raw = velocity
    tpdo.transmit()
    (frame,) = network.frames
    return frame


@pytest.mark.parametrize("node_id,velocity", [(1, 1500), (7, -123456), (127, 0)])
def test_cia402_velocity_actual_value_from_a_canopen_tpdo(node_id, velocity):
    ident, data = _drive_tpdo(node_id, velocity)
    assert ident == 0x180 + node_id  # the EDS's TPDO1 COB-ID
    assert decoders.decode_cia402_velocity(ident, data) == decoders.Cia402Velocity(node_id, velocity)


@pytest.mark.parametrize("unit,per_rev", [("rpm", 60.0), ("counts_per_s", 4096.0)])
def test_cia402_reader_converts_the_drives_unit(unit, per_rev):
    reader = Cia402Reader(cia402_conversion(unit, 4096, GEAR, DIRECTIONS), (1, 2, 3, 4))
    ident, data = _drive_tpdo(4, -3000)
    # wheel 3 (node 4, direction -1): -3000 units = -3000 / per_rev rev/s at the motor
    assert reader(ident, data) == (3, (pytest.approx(3000 / per_rev * 2 * math.pi / GEAR),))
    assert reader(0x180 + 9, data) is None     # node 9 drives no wheel
    assert reader(0x280 + 4, data) is None     # TPDO2 is not configured to carry 0x606C
    assert reader(ident, data[:5]) is None     # too short to hold 0x606C at byte 2


def test_cia402_reader_follows_another_mapping():
    # 0x606C alone on TPDO2 (COB-ID 0x280 + node): offset 0
    reader = Cia402Reader(cia402_conversion("rpm", 1, 1.0, (1, 1, 1)), (5, 6, 7),
                          cob_id_base=0x280, offset=0)
    assert reader(0x280 + 6, (-60).to_bytes(4, "little", signed=True)) == (
        1, (pytest.approx(-2 * math.pi),))


# ----------------------------------------------------------------- conversions

def test_readers_refuse_id_lists_that_do_not_fit_the_robot():
    conversion = odrive_conversion(1.0, (1, 1, 1))
    with pytest.raises(ValueError, match="3 distinct"):
        OdriveReader(conversion, (0, 1))
    with pytest.raises(ValueError, match="3 distinct"):
        VescReader(vesc_conversion(7, 1.0, (1, 1, 1)), (4, 4, 5))


def test_conversions_refuse_zero_factors_and_unknown_units():
    with pytest.raises(ValueError):
        native_conversion(0.01, 0.0, (1, 1, 1))
    with pytest.raises(ValueError):
        vesc_conversion(0, 1.0, (1, 1, 1))
    with pytest.raises(ValueError, match="velocity_unit"):
        cia402_conversion("rad/s", 1, 1.0, (1, 1, 1))
