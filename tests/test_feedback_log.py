"""``--feedback-log FILE.csv``: written as the samples arrive, whole lines, read back exactly; the
odometry it records against an integration of its own measured columns; bad paths refused."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time

import numpy as np
import pytest

from streamer.cli.common import FLAGS
from streamer.errors import InputError
from streamer.feedback import CommandedPlan, FeedbackSamples, analyse
from streamer.feedback.log import FeedbackLog, check_feedback_log_path, header
from streamer.feedback.logdata import load_feedback_log
from streamer.kinematics import Kinematics
from tests import feedback_synth as fs
from tests.helpers import REPO, cli_env


@pytest.fixture(scope="module")
def table():
    return fs.table3()


def _feed_while_logging(table, store_from, path, chunk=200, pause_s=0.01):
    """Copy ``store_from`` into a new store chunk by chunk while a FeedbackLog writes it."""
    plan, kin = CommandedPlan.from_table(table), Kinematics.from_robot(table.robot)
    store = FeedbackSamples(plan.n_wheels, store_from.count)
    log = FeedbackLog(path, store, plan, kin, lambda: fs.ORIGIN_NS).open().start()
    t_ns, radps = store_from.rows()
    seen_while_running = 0
    starts = range(0, t_ns.size, chunk)
    for start in starts:
        for t, row in zip(t_ns[start:start + chunk], radps[start:start + chunk]):
            have = np.flatnonzero(~np.isnan(row))
            store.append(int(t), int(have[0]), row[have[0]:have[-1] + 1].tolist())
        time.sleep(pause_s)
        if start == starts[len(starts) // 2]:  # half way: the writer has been at work meanwhile
            deadline = time.monotonic() + 30.0  # a generous wait, not a timing assertion
            while log.lines_written == 0 and time.monotonic() < deadline:
                time.sleep(0.01)
            seen_while_running = log.lines_written
    log.close()
    assert log.error is None
    return store, plan, kin, log, seen_while_running


@pytest.mark.parametrize("per_wheel", [False, True], ids=["native", "per-wheel"])
def test_the_log_is_written_as_it_goes_and_reads_back_exactly(table, tmp_path, per_wheel):
    plan = CommandedPlan.from_table(table)
    fine_t, fine = fs.motor_response(plan, 0.03, {0: 1.02})
    source = fs.sample(fine_t, fine, 200.0, per_wheel=per_wheel, noise_radps=0.05)
    path = tmp_path / "feedback.csv"
    store, plan, kin, log, seen = _feed_while_logging(table, source, path)
    assert 0 < seen < store.count  # lines were on disk before the stream ended
    text = path.read_text()
    first, second = text.splitlines()[:2]
    assert first.startswith("# units: t s after row 0 was sent")
    assert second.split(",") == header(3)
    data = load_feedback_log(path)
    t_ns, radps = store.rows()
    t_s = (t_ns - fs.ORIGIN_NS) * 1e-9
    assert data.t_s.tolist() == t_s.tolist()
    measured = ~np.isnan(radps)
    assert data.meas_radps[measured].tolist() == radps[measured].tolist()  # repr: exact
    rows = np.clip(np.floor(t_s * table.rate_hz).astype(int), 0, table.rows - 1)
    commanded = np.where((t_s < 0)[:, None], 0.0, table.wheel_radps[rows])
    np.testing.assert_array_equal(data.cmd_radps, commanded)
    report = analyse(store, plan, kin, fs.ORIGIN_NS, "synthetic")
    assert report.odometry is not None
    assert tuple(data.odometry[-1]) == pytest.approx(report.odometry.final_pose, abs=1e-9)


def test_the_logged_odometry_is_the_integral_of_the_logged_speeds(table, tmp_path):
    plan = CommandedPlan.from_table(table)
    fine_t, fine = fs.motor_response(plan, 0.03, {0: 1.02})
    source = fs.sample(fine_t, fine, 1000.0, per_wheel=False, noise_radps=0.05)
    path = tmp_path / "feedback.csv"
    _, plan, kin, _, _ = _feed_while_logging(table, source, path, chunk=2000)
    data = load_feedback_log(path)
    poses = fs.oracle_odometry(kin.inverse_matrix, plan.start_pose, data.t_s, data.meas_radps)
    end_error_mm = 1e3 * np.hypot(*(poses[-1, :2] - data.odometry[-1, :2]))
    assert end_error_mm < 1e-3  # the must-show asks 1 mm
    drift_mm = 1e3 * np.hypot(*(data.odometry[-1, :2] - data.plan[-1, :2]))
    assert drift_mm > 100.0  # and it shows the drift of the 2 % wheel


def test_the_writer_waits_for_row_0(table, tmp_path):
    plan, kin = CommandedPlan.from_table(table), Kinematics.from_robot(table.robot)
    store = FeedbackSamples(3, 16)
    origin: list[int | None] = [None]
    log = FeedbackLog(tmp_path / "f.csv", store, plan, kin, lambda: origin[0]).open()
    for k in range(4):
        store.append(1_000_000 * k, 0, [0.1 * k] * 3)
    assert log.write_new() and log.lines_written == 0
    origin[0] = 2_000_000  # row 0 went out at 2 ms: the first two samples are before it
    log.close()
    data = load_feedback_log(tmp_path / "f.csv")
    assert data.t_s.tolist() == pytest.approx([-0.002, -0.001, 0.0, 0.001])
    assert data.cmd_radps[:2].tolist() == [[0.0] * 3] * 2  # the start ticks command zero


_KILLED_WRITER = """
import sys, time
import numpy as np
from streamer.feedback import CommandedPlan, FeedbackSamples
from streamer.feedback.log import FeedbackLog
from streamer.kinematics import Kinematics
from tests import feedback_synth as fs
table = fs.table3()
plan, kin = CommandedPlan.from_table(table), Kinematics.from_robot(table.robot)
store = FeedbackSamples(3, 2_000_000)
FeedbackLog(sys.argv[1], store, plan, kin, lambda: 0).open().start()
k = 0
while True:
    for _ in range(50):
        store.append(k * 1_000_000, 0, [0.001 * k, -0.002 * k, 0.5])
        k += 1
    time.sleep(0.001)
"""


def test_a_log_survives_kill_9_with_whole_lines(tmp_path):
    path = tmp_path / "killed.csv"
    proc = subprocess.Popen([sys.executable, "-c", _KILLED_WRITER, str(path)], env=cli_env(),
                            cwd=REPO)
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and (not path.exists() or path.stat().st_size < 200_000):
            time.sleep(0.05)
    finally:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    text = path.read_text()
    lines = text.split("\n")
    body = [line for line in lines[2:-1]]
    assert len(body) > 500
    assert all(len(line.split(",")) == 1 + 3 + 3 + 6 for line in body)
    data = load_feedback_log(path)
    assert data.t_s.size == len(body)
    assert np.all(np.diff(data.t_s) > 0)


def test_a_line_cut_by_a_kill_is_left_out_and_a_bad_line_is_named(tmp_path):
    good = tmp_path / "good.csv"
    row = ",".join(["0.5"] * 13)
    good.write_text(f"# units: ...\n{','.join(header(3))}\n{row}\n{row}\n0.7,1,2")
    assert load_feedback_log(good).t_s.size == 2
    bad = tmp_path / "bad.csv"
    bad.write_text(f"# units: ...\n{','.join(header(3))}\n{row}\n1,2,x\n{row}\n")
    with pytest.raises(InputError, match="line 4: expected 13 numbers"):
        load_feedback_log(bad)
    table_csv = tmp_path / "table.csv"
    table_csv.write_text("# units: t s\nt,x,y,theta,vx,vy,omega,vx_body,vy_body,w0,w1,w2\n0,0,0\n")
    with pytest.raises(InputError, match="line 2 is not a feedback log header"):
        load_feedback_log(table_csv)
    empty = tmp_path / "empty.csv"
    empty.write_text(f"# units: ...\n{','.join(header(2))}\n")
    with pytest.raises(InputError, match="no samples"):
        load_feedback_log(empty)


def _refused(path, inputs=()):
    with pytest.raises(InputError) as info:
        check_feedback_log_path(path, inputs)
    return info.value.render(FLAGS)


def test_paths_that_cannot_be_a_log_are_refused_before_streaming(tmp_path):
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    mission = tmp_path / "m.toml"
    mission.write_text("")
    for path, why in ((tmp_path, "a directory"), (fifo, "a FIFO"), ("/dev/null", "device"),
                      (mission, "input"), (tmp_path / "nope" / "f.csv", "does not exist")):
        text = _refused(path, inputs=[mission])
        assert why in text and "--feedback-log" in text and "\n" not in text
    assert check_feedback_log_path(tmp_path / "new.csv") == (tmp_path / "new.csv").resolve()


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes anywhere: no unwritable place to try")
def test_an_unwritable_directory_is_refused(tmp_path):
    locked = tmp_path / "locked"
    locked.mkdir(mode=0o500)
    assert "not writable" in _refused(locked / "f.csv")


def test_a_file_the_writer_cannot_open_is_bad_input(table, tmp_path):
    plan, kin = CommandedPlan.from_table(table), Kinematics.from_robot(table.robot)
    log = FeedbackLog(tmp_path / "gone" / "f.csv", FeedbackSamples(3, 4), plan, kin, lambda: 0)
    with pytest.raises(InputError, match="cannot be written"):
        log.open()


def test_the_writer_thread_does_not_hold_up_a_reader(table, tmp_path):
    """close() from another thread while the writer runs: every sample ends up in the file once."""
    plan, kin = CommandedPlan.from_table(table), Kinematics.from_robot(table.robot)
    store = FeedbackSamples(3, 20_000)
    log = FeedbackLog(tmp_path / "f.csv", store, plan, kin, lambda: 0).open().start()

    def feed() -> None:
        for k in range(20_000):
            store.append(k * 100_000, 0, [1.0, 2.0, 3.0])

    feeder = threading.Thread(target=feed)
    feeder.start()
    feeder.join()
    log.close()
    log.close()  # idempotent
    assert load_feedback_log(tmp_path / "f.csv").t_s.size == 20_000 == log.lines_written
