"""The host side of the handshake against the simulated base (python-can virtual bus): agreed,
mismatch (exit 2 naming ours and the firmware's value), no answer (exit 1 naming --no-handshake),
--no-handshake (live, as protocol-1 firmware expects), live-only firmware, a second host (BUSY)."""

from __future__ import annotations

import dataclasses
import struct
import threading
import time

import can

import pytest

import firmware_protocol as fp
from streamer.cli import main
from streamer.errors import InputError
from streamer.session import LinkOptions, LoopOptions, PlaybackOptions, run_session
from streamer.sim import SimulatedBase, firmware_config
from tests.hoststream import channel, short_table


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    return short_table(tmp_path_factory.mktemp("hs"))


@pytest.fixture(scope="module")
def table_path(table, tmp_path_factory):
    path = tmp_path_factory.mktemp("hs-npz") / "short.npz"
    table.save(path)
    return path


def sim_on(table, ch, **changes):
    config = dataclasses.replace(firmware_config(table, table.stream.base_id), **changes)
    return SimulatedBase(table, ch, config=config).start()


def test_dry_run_agrees_and_plays_buffered(table):
    session = run_session(table, table.stream, LinkOptions(dry_run=True))
    hs = session.handshake
    assert hs is not None and hs.buffered and hs.version == fp.PROTOCOL_VERSION
    assert (hs.wheels, hs.rate_hz) == (table.n_wheels, table.rate_hz)
    # the accel step sent is the robot's limit per tick, rounded down, and never above the firmware's
    robot = table.robot
    per_tick_lsb = robot.max_wheel_accel_radps2 / table.rate_hz / table.scale_radps_per_lsb
    assert hs.accel_step_lsb <= per_tick_lsb < hs.accel_step_lsb + 1
    assert hs.accel_step_lsb <= hs.firmware_accel_step_lsb
    assert session.result.error is None and session.sim.buffered and session.sim.rows_in_order
    assert session.firmware is not None and session.firmware.pages > 0


def test_a_wheel_count_mismatch_is_bad_input_naming_both_values(table):
    ch = channel()
    sim = sim_on(table, ch, wheels=4)
    try:
        with pytest.raises(InputError) as caught:
            run_session(table, table.stream, LinkOptions(interface="virtual", channel=ch))
    finally:
        report = sim.finish()
    assert caught.value.exit_code == 2
    assert "wheel count: ours 3, the firmware's 4" in str(caught.value)
    assert report.ticks_applied == 0  # nothing was enabled


def test_the_cli_says_rate_and_scale_mismatches_and_exits_2(table, table_path, capsys):
    ch = channel()
    sim = sim_on(table, ch, rate_mhz=500_000, scale_radps_per_lsb=0.001)
    try:
        code = main(["stream", str(table_path), "--interface", "virtual", "--channel", ch, "--quiet"])
    finally:
        sim.finish()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1, err
    assert "rate: ours 1000 Hz, the firmware's 500 Hz" in err[0]
    assert "scale: ours 0.01 rad/s per LSB, the firmware's 0.001" in err[0]
    assert "Traceback" not in err[0]


def test_no_answer_is_exit_1_naming_no_handshake(table_path, capsys):
    code = main(["stream", str(table_path), "--interface", "virtual", "--channel", channel(),
                 "--quiet", "--handshake-ms", "100"])
    err = capsys.readouterr().err
    assert code == 1
    assert "no handshake answer" in err and "100 ms" in err and "--no-handshake" in err


def test_no_handshake_streams_live_to_protocol_1_firmware(table, table_path, capsys):
    ch = channel()
    sim = SimulatedBase(table, ch).start()
    try:
        code = main(["stream", str(table_path), "--interface", "virtual", "--channel", ch,
                     "--quiet", "--no-handshake", "--max-skipped", "none"])  # stalls: not tested
    finally:
        report = sim.finish()
    out = capsys.readouterr().out
    assert code == 0
    assert not any(line.startswith("handshake") for line in out.splitlines())
    assert "stall cost     live mode" in out
    # nothing the firmware applied is confirmed without the handshake: never ok
    verdict = next(line for line in out.splitlines() if line.startswith("verdict"))
    assert verdict.startswith("verdict        degraded") and "unconfirmed: no handshake" in verdict
    # STOP x3 before row 0 (the session edge of a protocol-1 firmware), then x3 at the end
    assert not report.buffered and report.ticks_applied > 0 and report.stop_count == 6


def test_live_only_firmware_gets_live_mode_and_refuses_buffered(table, table_path, capsys):
    ch = channel()
    sim = sim_on(table, ch, modes=fp.Mode.LIVE)
    try:
        session = run_session(table, table.stream, LinkOptions(interface="virtual", channel=ch),
                              loop=LoopOptions(max_skipped=None))  # this machine's stalls: not what is tested
    finally:
        report = sim.finish()
    assert session.handshake is not None and not session.handshake.buffered
    assert session.buffered is None and not report.buffered and report.ticks_applied > 0
    ch = channel()
    sim = sim_on(table, ch, modes=fp.Mode.LIVE)
    try:
        code = main(["stream", str(table_path), "--interface", "virtual", "--channel", ch,
                     "--quiet", "--mode", "buffered"])
    finally:
        sim.finish()
    assert code == 2
    assert "mode: ours buffered, the firmware supports live" in capsys.readouterr().err


@pytest.mark.parametrize("args, needle", [
    (["--mode", "buffered", "--no-handshake"], "--no-handshake"),
    (["--lead-ms", "0"], "--lead-ms"),
    (["--handshake-ms", "-1"], "--handshake-ms"),
    (["--protocol", "odrive", "--mode", "buffered"], "no ring"),
])
def test_contradicting_options_are_bad_input(table_path, capsys, args, needle):
    code = main(["stream", str(table_path), "--interface", "virtual", "--channel", channel(),
                 "--quiet", *args])
    assert code == 2 and needle in capsys.readouterr().err


class ProtocolTwoFirmware:
    """The handshake answer of a protocol-2 firmware (ECHO_A and ECHO_B as PROTOCOL.md v2 laid them
    out: kind 2 with version 2, kind 3), sent on a virtual bus when CONFIG_B arrives; a protocol-2
    firmware counts the SESSION frame as an unknown opcode and answers CONFIG_A + CONFIG_B."""

    def __init__(self, table, ch: str) -> None:
        import threading

        import can
        self.bus = can.Bus(interface="virtual", channel=ch)
        self.base = table.stream.base_id
        rate = round(table.rate_hz * 1000)
        self.echo = [bytes([2, 2, table.n_wheels, 3]) + rate.to_bytes(4, "little"),
                     bytes([3, 0]) + (400).to_bytes(2, "little") + struct.pack("<f", table.scale_radps_per_lsb)]
        self.controls: list[int] = []
        self.other_frames = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        import can
        while not self.stop.is_set():
            msg = self.bus.recv(0.01)
            if msg is not None and msg.arbitration_id != self.base + 7:
                self.other_frames += 1
            elif msg is not None:
                self.controls.append(msg.data[0])
                if msg.data[0] == 2:
                    for data in self.echo:
                        self.bus.send(can.Message(arbitration_id=self.base + 6, data=data, is_extended_id=False))

    def close(self) -> None:
        self.stop.set()
        self.thread.join(2)
        self.bus.shutdown()


def test_a_protocol_2_firmware_is_refused_naming_its_version(table_path, table, capsys):
    ch = channel()
    firmware = ProtocolTwoFirmware(table, ch)
    try:
        code = main(["stream", str(table_path), "--interface", "virtual", "--channel", ch, "--quiet"])
    finally:
        firmware.close()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1, err
    assert "speaks protocol 2" in err[0] and f"protocol {fp.PROTOCOL_VERSION}" in err[0]
    assert "--no-handshake" in err[0] and "Traceback" not in err[0]
    assert firmware.controls == [6, 1, 2]  # SESSION, CONFIG_A, CONFIG_B: no CLEAR, PLAY or row after
    assert firmware.other_frames == 0


def test_a_second_host_is_answered_busy_while_the_first_plays_and_sends_no_row(tmp_path, table_path,
                                                                               capsys):
    """Two hosts on one bus: the second one's handshake, while the first one's table plays, is
    answered BUSY -- exit 1, one line naming it -- and the first one's table plays to its end,
    every row once and in order (the fast twin of the vcan0 test with two processes)."""
    ch = channel()
    long_table = short_table(tmp_path, length_m=3.0, speed_mps=0.5)
    long_path = tmp_path / "long.npz"
    long_table.save(long_path)
    sim = SimulatedBase(long_table, ch).start()
    first: dict = {}
    thread = threading.Thread(target=lambda: first.update(session=run_session(
        long_table, long_table.stream, LinkOptions(interface="virtual", channel=ch))))
    watch = can.Bus(interface="virtual", channel=ch)
    try:
        thread.start()
        sync_id, deadline = long_table.stream.base_id + 2, time.monotonic() + 60
        while time.monotonic() < deadline:  # a queued row 1 s into the table: the ring plays
            msg = watch.recv(0.5)
            if (msg is not None and msg.arbitration_id == sync_id and msg.dlc == 4
                    and int.from_bytes(msg.data[:2], "little") >= 1000):
                break
        code = main(["stream", str(table_path), "--interface", "virtual",
                     "--channel", ch, "--quiet"])
        playing = thread.is_alive()
        thread.join(120)
    finally:
        watch.shutdown()
        report = sim.finish()
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1 and len(err) == 1 and "busy with another session" in err[0], err
    assert playing, "the first table ended before the second handshake: no test"
    session = first["session"]
    assert session.result.error is None and session.verdict.word == "ok", session.verdict.line()
    assert report.rows_in_order and report.ticks_applied == long_table.rows
