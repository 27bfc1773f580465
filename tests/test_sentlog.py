"""``--log``: written by a thread from the loop's records while the stream runs (the loop
only stores the index it sent), in python-can's formats; a process killed mid-stream
leaves what it sent; a path that cannot be a log is bad input before the first frame."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import can
import numpy as np
import pytest

import firmware_protocol as fp
from streamer.errors import InputError
from streamer.loop import Streamer
from streamer.mission import StreamConfig
from streamer.protocols.native import NativeAdapter
from streamer.sentlog import SentLog, check_log_path, frame_messages
from streamer.transport.can_bus import message_from_record
from tests.helpers import EXAMPLES, assert_bad_input, cli_env, run_cli
from tests.loopfakes import FakeClock, FakeTable, RecordingTransport

WAIT_S = 30.0  # bounded waits for another thread/process on a shared machine (never asserted)


class CanRecording(RecordingTransport):
    kind = "can"  # frames are can.Message, as on a real bus


def logged(path) -> list[tuple[int, bytes]]:
    return [(m.arbitration_id, bytes(m.data)) for m in can.LogReader(str(path))]


def sent(transport: RecordingTransport) -> list[tuple[int, bytes]]:
    """What the transport was handed (raw can_frame records or messages), decoded by the
    transport's own record reader: an oracle independent of the log writer's."""
    out = []
    for s in transport.sent:
        for frame in s.frames:
            m = frame if isinstance(frame, can.Message) else message_from_record(frame)
            out.append((m.arbitration_id, bytes(m.data)))
    return out


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_the_log_has_every_frame_sent_and_grows_while_the_stream_runs(tmp_path, suffix):
    path = tmp_path / f"sent{suffix}"
    clock = FakeClock()
    grew_during_stream: list[bool] = []

    class Watching(CanRecording):
        def _send_tick(self, frames):
            super()._send_tick(frames)
            if self.calls == 300 and suffix == ".log":  # text: readable while being written
                end = time.monotonic() + WAIT_S
                while not path.stat().st_size and time.monotonic() < end:
                    time.sleep(0.01)  # the writer thread runs while the loop waits here
                grew_during_stream.append(bool(logged(path)))

    transport = Watching(clock).open()
    adapter = NativeAdapter(FakeTable(np.full((500, 3), 10.0), 1000.0), "can", StreamConfig())
    streamer = Streamer(transport, adapter, rate_hz=1000.0, max_wheel_accel_radps2=400.0,
                        clock_ns=clock.clock_ns, sleep_s=clock.sleep_s)
    log = SentLog(path).open()
    log.start(streamer)
    result = streamer.run()
    log.close()
    assert log.error is None and result.stop_sent
    assert logged(path) == sent(transport)  # every frame: table, ramp, STOP, in order
    assert log.frames_written == result.frames_sent == len(sent(transport))
    if suffix == ".log":
        assert grew_during_stream == [True]


def test_a_process_killed_mid_stream_leaves_the_frames_it_sent(tmp_path):
    path = tmp_path / "sent.log"
    proc = subprocess.Popen([sys.executable, "-m", "streamer", "stream",
                             str(EXAMPLES / "table3.toml"), "--dry-run", "--quiet", "--log",
                             str(path)], env=cli_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    try:
        end = time.monotonic() + WAIT_S
        while time.monotonic() < end and (not path.exists() or path.stat().st_size < 10_000):
            time.sleep(0.02)
        proc.send_signal(signal.SIGKILL)  # no handler, no close: only what was written stays
        proc.communicate(timeout=WAIT_S)
    finally:
        proc.kill()
    frames = list(can.LogReader(str(path)))
    syncs = [int.from_bytes(m.data[:2], "little") for m in frames
             if m.arbitration_id == fp.DEFAULT_BASE_ID + 2]
    assert len(syncs) > 100  # it was written as the stream went
    assert syncs[0] == 0 and all(b > a for a, b in zip(syncs, syncs[1:]))  # the rows, in order
    assert not any(m.arbitration_id == fp.DEFAULT_BASE_ID + 3 for m in frames)  # no STOP: killed


def test_raw_socketcan_frames_are_logged_like_messages():
    raw = (0x102).to_bytes(4, "little") + bytes([4, 0, 0, 0]) + bytes([7, 0, 1, 9, 0, 0, 0, 0])
    (msg,) = frame_messages([raw], 12.5)
    assert (msg.arbitration_id, bytes(msg.data), msg.dlc, msg.timestamp) == \
        (0x102, bytes([7, 0, 1, 9]), 4, 12.5)
    assert not msg.is_extended_id and not msg.is_rx


def test_paths_that_cannot_be_a_log_are_bad_input(tmp_path):
    fifo = tmp_path / "pipe.log"
    os.mkfifo(fifo)
    (tmp_path / "dir.log").mkdir()
    table = tmp_path / "t.log"
    table.write_text("")
    for path, needle in ((tmp_path / "x.txt2", "format"), (fifo, "not a regular file"),
                         (tmp_path / "dir.log", "directory"), (tmp_path / "no" / "x.log",
                                                                "no such directory")):
        with pytest.raises(InputError, match=needle):
            check_log_path(path)
    with pytest.raises(InputError, match="own input"):
        check_log_path(table, [table])
    check_log_path(tmp_path / "fresh.log")  # a new file in a writable directory is fine
    assert not (tmp_path / "fresh.log").exists()


@pytest.mark.parametrize("log", ["missing/sent.log", "dir.log"])
def test_an_unwritable_log_is_exit_2_before_the_first_frame(tmp_path, log):
    (tmp_path / "dir.log").mkdir()
    table = tmp_path / "t.npz"
    proc = run_cli("plan", EXAMPLES / "table2.toml", "-o", table)
    assert proc.returncode == 0, proc.stderr
    proc = run_cli("stream", table, "--dry-run", "--quiet", "--log", tmp_path / log)
    assert_bad_input(proc, "--log", log.split("/")[-1])
    assert "streaming" not in proc.stdout and "rows sent" not in proc.stdout  # nothing went out
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir.log", "t.npz"]


def test_the_log_cannot_be_the_table_it_streams(tmp_path):
    table = tmp_path / "t.log"  # a table saved under a log's name (a slip of the keyboard)
    proc = run_cli("plan", EXAMPLES / "table2.toml", "-o", tmp_path / "t.npz")
    assert proc.returncode == 0, proc.stderr
    os.link(tmp_path / "t.npz", table)
    before = table.read_bytes()
    assert_bad_input(run_cli("stream", tmp_path / "t.npz", "--dry-run", "--log", table),
                     "own input")
    assert table.read_bytes() == before


def test_the_writer_thread_is_not_the_loop_thread(tmp_path):
    names: list[str] = []
    real = SentLog._write_new

    def spy(self):
        names.append(threading.current_thread().name)
        return real(self)

    clock = FakeClock()
    transport = CanRecording(clock).open()
    adapter = NativeAdapter(FakeTable(np.full((50, 3), 1.0), 1000.0), "can", StreamConfig())
    streamer = Streamer(transport, adapter, rate_hz=1000.0, max_wheel_accel_radps2=400.0,
                        clock_ns=clock.clock_ns, sleep_s=clock.sleep_s)
    log = SentLog(tmp_path / "s.log").open()
    SentLog._write_new = spy
    try:
        log.start(streamer)
        time.sleep(0.2)
        streamer.run()
        log.close()
    finally:
        SentLog._write_new = real
    assert "sent-log" in names  # the periodic rounds run in the writer's own thread
    assert logged(tmp_path / "s.log") == sent(transport)
