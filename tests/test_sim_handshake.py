"""The simulated base answers the handshake: a CONFIG (CONTROL SESSION + CONFIG_A + CONFIG_B on B+7)
gets the STATUS echo of the firmware's own configuration, with the mismatch bits of what differs,
then a STATE page that carries the session it took (or the one it kept) and its boot id; CONFIG_A +
CONFIG_B without SESSION (a protocol-2 host) is answered INCOMPLETE."""

from __future__ import annotations

import uuid

import can
import pytest

import firmware_protocol as fp
from streamer import examples
from streamer.mission import load_mission
from streamer.sim import SimulatedBase, firmware_config
from streamer.tablebuild import build_table


@pytest.fixture(scope="module")
def table3():
    table, _ = build_table(load_mission(examples.path("table3")), rate_hz=1000.0)
    return table


def echo_of(table, *ops) -> tuple[object, object, object]:
    """ECHO_A, ECHO_B and the STATE page after them, for the CONTROL frames ``ops``."""
    channel = f"hs-{uuid.uuid4().hex}"
    sim = SimulatedBase(table, channel, base_id=table.stream.base_id).start()
    host = can.Bus(interface="virtual", channel=channel)
    try:
        for op in ops:
            arbitration_id, data = fp.encode_can_frame(op, table.stream.base_id)
            host.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))
        pages = []
        while len(pages) < 3:
            msg = host.recv(5.0)
            assert msg is not None, "no STATUS echo"
            pages.append(fp.decode_can_frame(msg.arbitration_id, msg.data, table.stream.base_id))
    finally:
        host.shutdown()
        sim.finish()
    return pages[0], pages[1], pages[2]


def test_sim_echoes_a_matching_config(table3):
    cfg = firmware_config(table3, table3.stream.base_id)
    a = fp.ControlConfigA(1, table3.n_wheels, fp.Mode.LIVE, round(table3.rate_hz * 1000))
    b = fp.ControlConfigB(1, cfg.accel_step_lsb, table3.scale_radps_per_lsb)
    echo_a, echo_b, state = echo_of(table3, fp.ControlSession(1, 0xC0DE), a, b)
    assert echo_a == fp.StatusEchoA(fp.PROTOCOL_VERSION, table3.n_wheels,
                                    fp.Mode.LIVE | fp.Mode.BUFFERED | fp.Mode.SEGMENTS, round(table3.rate_hz * 1000))
    assert echo_b.result == 0 and echo_b.accel_step == cfg.accel_step_lsb
    assert echo_b.scale == pytest.approx(table3.scale_radps_per_lsb, rel=1e-7)
    assert isinstance(state, fp.StatusState) and state.session == 0xC0DE


def test_sim_flags_a_wrong_scale_and_wheel_count(table3):
    a = fp.ControlConfigA(2, table3.n_wheels + 1, fp.Mode.LIVE, round(table3.rate_hz * 1000))
    b = fp.ControlConfigB(2, 1, table3.scale_radps_per_lsb / 10)
    _, echo_b, state = echo_of(table3, fp.ControlSession(2, 0xC0DE), a, b)
    assert echo_b.result == fp.ConfigResult.WHEELS | fp.ConfigResult.SCALE
    assert state.session == 0  # refused: the session was not taken


def test_sim_answers_a_protocol_2_config_incomplete(table3):
    cfg = firmware_config(table3, table3.stream.base_id)
    a = fp.ControlConfigA(3, table3.n_wheels, fp.Mode.LIVE, round(table3.rate_hz * 1000))
    b = fp.ControlConfigB(3, cfg.accel_step_lsb, table3.scale_radps_per_lsb)
    _, echo_b, _ = echo_of(table3, a, b)
    assert echo_b.result == fp.ConfigResult.INCOMPLETE
