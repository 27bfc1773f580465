"""The simulated base answers the handshake: a CONFIG (CONTROL CONFIG_A + CONFIG_B on B+7) gets the
STATUS echo of the firmware's own configuration, with the mismatch bits of what differs."""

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


def echo_of(table, a: fp.ControlConfigA, b: fp.ControlConfigB) -> tuple[object, object]:
    channel = f"hs-{uuid.uuid4().hex}"
    sim = SimulatedBase(table, channel, base_id=table.stream.base_id).start()
    host = can.Bus(interface="virtual", channel=channel)
    try:
        for op in (a, b):
            arbitration_id, data = fp.encode_can_frame(op, table.stream.base_id)
            host.send(can.Message(arbitration_id=arbitration_id, data=data, is_extended_id=False))
        pages = []
        while len(pages) < 2:
            msg = host.recv(5.0)
            assert msg is not None, "no STATUS echo"
            pages.append(fp.decode_can_frame(msg.arbitration_id, msg.data, table.stream.base_id))
    finally:
        host.shutdown()
        sim.finish()
    return pages[0], pages[1]


def test_sim_echoes_a_matching_config(table3):
    cfg = firmware_config(table3, table3.stream.base_id)
    a = fp.ControlConfigA(1, table3.n_wheels, fp.Mode.LIVE, round(table3.rate_hz * 1000))
    b = fp.ControlConfigB(1, cfg.accel_step_lsb, table3.scale_radps_per_lsb)
    echo_a, echo_b = echo_of(table3, a, b)
    assert echo_a == fp.StatusEchoA(fp.PROTOCOL_VERSION, table3.n_wheels, fp.Mode.LIVE | fp.Mode.BUFFERED,
                                    round(table3.rate_hz * 1000))
    assert echo_b.result == 0 and echo_b.accel_step == cfg.accel_step_lsb
    assert echo_b.scale == pytest.approx(table3.scale_radps_per_lsb, rel=1e-7)


def test_sim_flags_a_wrong_scale_and_wheel_count(table3):
    a = fp.ControlConfigA(2, table3.n_wheels + 1, fp.Mode.LIVE, round(table3.rate_hz * 1000))
    b = fp.ControlConfigB(2, 1, table3.scale_radps_per_lsb / 10)
    _, echo_b = echo_of(table3, a, b)
    assert echo_b.result == fp.ConfigResult.WHEELS | fp.ConfigResult.SCALE
