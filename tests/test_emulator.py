"""The firmware emulator (``python -m firmware_protocol emulate``) on a real pty, fed by
``python -m streamer stream --serial``: two processes (the emulator opens the pty itself with
``--pty PATH``; ``--serial`` of an existing pty is tested too), each on its own clock.  What is asserted holds however the shared machine stalls them: no applied output ever
changes by more than the accel step, outputs only move towards their target, the table's rows are
played as sent, and the end (or a watchdog trip) is a ramp to zero, then DISARMED; after a trip the
rest of that stream never arms again (arming is an edge of a session)."""

from __future__ import annotations

import os
import select
import shutil
import subprocess
import sys
import time
import tty
from pathlib import Path

import numpy as np
import pytest

from firmware_protocol import PROTOCOL_VERSION, SerialStreamDecoder, emulator
from firmware_protocol.definition import ConfigResult, Mode, ReceiverState
from firmware_protocol.messages import (ControlConfigA, ControlConfigB, ControlSession, StatusEchoA,
                                        StatusEchoB, StatusState)
from firmware_protocol.serial import encode_serial_multiplexed
from streamer.mission import load_mission
from streamer.tablebuild import build_table
from tests.emulator_support import pty_links, reaper  # noqa: F401 (fixtures)
from tests.emulator_support import (ACCEL_STEP_LSB, MOVING_END, EmulatorRun, Reaper,
                                    applied_in_verdict, assert_no_step,
                                    assert_states_are_consistent, exact_ticks, read_trace,
                                    start_streamer, stall, summary_counts, wait_streaming)
from tests.helpers import cli_env

needs_cc = pytest.mark.usefixtures("cc_tool")
needs_socat = pytest.mark.usefixtures("socat_tool")


@pytest.fixture(scope="module")
def table(tmp_path_factory) -> tuple[Path, np.ndarray]:
    path = tmp_path_factory.mktemp("emu") / "moving_end.npz"
    (path.parent / "moving_end.toml").write_text(MOVING_END)
    table, _ = build_table(load_mission(path.parent / "moving_end.toml"), rate_hz=1000.0)
    table.save(path)
    payload = table.payload_lsb()
    assert payload[-1].any()  # the safe stop has a ramp to play
    return path, payload




def finish(run: EmulatorRun, streamer: subprocess.Popen, host_ok: bool = True,
           said: list[str] | None = None):
    """The streamer's end (exit 0 unless ``host_ok`` is False: then its verdict is not what is
    tested; ``said`` gets its stdout and stderr), then the emulator's: its summary counts and its
    trace."""
    out, err = streamer.communicate(timeout=120)
    if said is not None:
        said += [out, err]
    # a machine freeze past the 20 ms watchdog in live mode ends the stream on the firmware's
    # trip (exit 1 naming it): what the rest checks (no step, a ramp, at rest) holds then too
    tripped = streamer.returncode == 1 and "the firmware's watchdog tripped" in err
    assert streamer.returncode == 0 or not host_ok or tripped, err
    time.sleep(0.1)  # the emulator's DISARMED ticks after the STOP frames
    code, summary, trace = run.stop()
    assert code == 128 + 15, summary
    counts = summary_counts(summary)
    assert counts["ticks"] == len(trace.state) == counts["log rows"]
    assert (np.diff(trace.t_ns) >= 0).all()  # back-to-back catch-up ticks may share a clock reading
    assert counts["watchdog trips"] >= 1 or not tripped, (err, counts)  # what the host said
    counts["tripped"] = int(tripped)
    return counts, trace


@needs_cc
def test_the_emulator_plays_a_streamed_table_and_ramps_out_at_the_end(tmp_path, table, pty_links,
                                                                      reaper):
    path, payload = table
    run = EmulatorRun(reaper, tmp_path, pty_links[0])
    streamer = start_streamer(reaper, path, pty_links[1])
    said: list[str] = []
    counts, trace = finish(run, streamer, said=said)
    assert_no_step(trace)
    assert_states_are_consistent(trace, payload)
    # the verdict's count of rows applied is the firmware's own (its safe stop's ramp rows carry
    # STOP: the firmware ramps out itself and applies none of them)
    said_applied = applied_in_verdict(said[0], len(payload))
    assert said_applied == counts["applied"] or said_applied is None, (said[0], counts)
    exact = exact_ticks(trace, payload)
    # the table's rows, as sent (all of it, unless a machine freeze tripped the watchdog: then
    # the rows up to the trip, checked tick by tick above)
    assert counts["tripped"] or len(set(trace.seq[exact])) >= len(payload) // 10
    assert counts["applied"] >= len(set(trace.seq[exact]))
    # the end: from the last ARMED tick (moving: the table ends at speed) STOPPING through the
    # ramp, then DISARMED at rest; no step on the way (assert_no_step) makes it a ramp
    last_armed = max(k for k, s in enumerate(trace.state) if s == "ARMED")
    tail = trace.runs()[-1]
    assert tail[0] == "DISARMED" and not trace.w[tail[1]:].any()
    assert set(trace.state[last_armed + 1:tail[1]]) <= {"STOPPING"}
    assert trace.w[last_armed].any() or counts["tripped"]  # a trip may come in the still rows
    if np.abs(trace.w[last_armed]).max() > ACCEL_STEP_LSB:  # else DISARMED in the next tick
        assert trace.state[last_armed + 1] == "STOPPING", trace.w[last_armed]
    moving_ticks = int(np.abs(trace.w[last_armed + 1:]).max(axis=1).astype(bool).sum())
    assert moving_ticks >= np.abs(trace.w[last_armed]).max() // ACCEL_STEP_LSB - 1


@needs_cc
def test_a_stalled_streamer_trips_the_watchdog_and_that_stream_never_arms_again(tmp_path, table,
                                                                                 pty_links, reaper):
    path, payload = table
    run = EmulatorRun(reaper, tmp_path, pty_links[0])
    streamer = start_streamer(reaper, path, pty_links[1])
    wait_streaming(streamer)
    stall(streamer, after_s=1.0, for_s=0.1)  # 100 ms SIGSTOP mid-table: 5 watchdog periods
    said: list[str] = []
    counts, trace = finish(run, streamer, host_ok=False, said=said)
    # the host sees the trip in the firmware's STATE page: a safe stop, exit 1 naming it
    assert streamer.returncode == 1 and "the firmware's watchdog tripped" in said[1], said
    assert counts["watchdog trips"] >= 1
    assert_no_step(trace)
    assert_states_are_consistent(trace, payload)
    # a trip mid-table: STOPPING from a moving output while the table still had rows to play ...
    runs = trace.runs()
    trips = [(s, a, b) for s, a, b in runs if s == "STOPPING" and trace.w[a - 1].any()
             and trace.seq[a - 1] < len(payload) - 1]
    assert trips, runs
    _, first, last = trips[0]
    assert np.abs(trace.w[first - 1]).max() > ACCEL_STEP_LSB  # ... so the ramp-out takes ticks
    # ... then the rows the streamer sent on before it saw the trip arrive, but nothing arms: no
    # new session
    assert "ARMED" not in trace.state[last:], runs
    # (whether the resumed streamer sent rows before it read the trip depends on this machine's
    # timing: those it sent were refused, counted as ignored; none armed, as checked above)
    assert [s for s, _, _ in runs].count("ARMED") == 1


# --------------------------------------------------------------------------- the command itself


def emulate(*args: str, env: dict[str, str] | None = None, timeout: float = 120.0):
    return subprocess.run([sys.executable, "-m", "firmware_protocol", "emulate", *args],
                          env=cli_env(env), capture_output=True, text=True, timeout=timeout)


@pytest.fixture()
def pty_path():
    master, slave = os.openpty()
    yield os.ttyname(slave)
    os.close(slave)
    os.close(master)


def assert_exit_2(proc: subprocess.CompletedProcess, *needles: str) -> None:
    assert proc.returncode == 2, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert "Traceback" not in proc.stderr, proc.stderr
    # one line, or argparse's usage then its one error line
    assert len(lines) == 1 or lines[0].startswith("usage:"), proc.stderr
    for needle in needles:
        assert needle in lines[-1], (needle, lines[-1])


def test_no_c_compiler_is_bad_input(pty_path: str, tmp_path: Path) -> None:
    proc = emulate("--serial", pty_path, "--wheels", "3", "--log", str(tmp_path / "x.csv"),
                   env={"CC": str(tmp_path / "no-such-cc")})
    assert_exit_2(proc, "no C compiler", "no-such-cc", "CC")
    assert not (tmp_path / "x.csv").exists()


@pytest.mark.parametrize("args,needles", [
    (["--serial", "/dev/no-such-port"], ["/dev/no-such-port", "--serial"]),
    (["--can", "nosuchcan7"], ["nosuchcan7", "ip link add"]),
    (["--baud", "1234"], ["--baud 1234"]),
    (["--accel-step", "0"], ["--accel-step 0"]),
    (["--log", "/"], ["--log /", "directory"]),
    (["--log", "/no/such/dir/x.csv"], ["/no/such/dir", "writable directory"]),
    (["--wheels", "9"], ["--wheels"]),
])
def test_bad_arguments_are_exit_2(pty_path: str, args: list[str], needles: list[str]) -> None:
    link = [] if args[0] in ("--serial", "--can") else ["--serial", pty_path]
    wheels = [] if "--wheels" in args else ["--wheels", "3"]
    assert_exit_2(emulate(*link, *wheels, *args), *needles)


@needs_cc
def test_the_build_is_cached_and_keyed_by_sources_and_compiler(tmp_path: Path) -> None:
    first = emulator.build()
    stamp = first.stat().st_mtime_ns
    assert emulator.build() == first and first.stat().st_mtime_ns == stamp  # not rebuilt
    cc = emulator.compiler()
    sources = emulator._sources()
    key = emulator.build_key(cc, sources)
    assert first.parent.name == key
    edited = dict(sources, **{emulator.SOURCE: sources[emulator.SOURCE] + b"\n"})
    assert emulator.build_key(cc, edited) != key
    other_cc = shutil.which("gcc") if os.path.realpath(cc) != os.path.realpath(
        shutil.which("gcc") or cc) else shutil.which("clang")
    if other_cc and os.path.realpath(other_cc) != os.path.realpath(cc):
        assert emulator.build_key(other_cc, sources) != key


@needs_cc
def test_duration_ends_the_run_after_that_many_ticks(pty_path: str, tmp_path: Path) -> None:
    log = tmp_path / "idle.csv"
    proc = emulate("--serial", pty_path, "--wheels", "4", "--rate", "500", "--duration", "0.3",
                   "--log", str(log))
    assert proc.returncode == 0, proc.stderr
    summary = proc.stderr.strip().splitlines()[-1]
    counts = summary_counts(summary)
    assert counts["ticks"] == 150 == counts["log rows"]  # 0.3 s at 500 Hz, however late it woke
    lines = log.read_text().splitlines()
    assert lines[0] == "t_ns,state,seq,w0,w1,w2,w3" and len(lines) == 151
    assert all(line.split(",")[1:] == ["DISARMED", "0", "0", "0", "0", "0"] for line in lines[1:])
    # its own clock, absolute ticks: tick k never runs before k periods (2 ms) after the start
    t_ns = np.array([int(line.split(",")[0]) for line in lines[1:]])
    assert (t_ns >= np.arange(150) * 2_000_000).all()
    assert counts["applied"] == 0 and counts["watchdog trips"] == 0


@needs_cc
@pytest.mark.parametrize("signo", [2, 15])
def test_a_signal_ends_the_run_with_the_summary_and_the_whole_log(pty_path: str, tmp_path: Path,
                                                                  signo: int, reaper) -> None:
    run = EmulatorRun(reaper, tmp_path, ["--serial", pty_path], 2)
    time.sleep(0.2)
    run.proc.send_signal(signo)
    _, err = run.proc.communicate(timeout=60)
    assert run.proc.returncode == 128 + signo
    counts = summary_counts(err.strip().splitlines()[-1])
    lines = run.log.read_text().splitlines()
    assert lines[0] == "t_ns,state,seq,w0,w1" and len(lines) == 1 + counts["ticks"] > 1
    assert not list(tmp_path.glob("*.tmp.*"))  # written in place: no temporary beside it


@needs_cc
def test_a_killed_emulator_leaves_its_log_up_to_then(pty_path: str, tmp_path: Path, reaper) -> None:
    """kill -9 cannot be caught: the log is written as the emulator runs (flushed every 20 ms),
    so what it had logged is in the file, in whole lines, not lost in a temporary."""
    run = EmulatorRun(reaper, tmp_path, ["--serial", pty_path], 2)
    deadline = time.monotonic() + 60
    while run.log.stat().st_size < 2000:  # a few dozen rows, however loaded the machine
        assert time.monotonic() < deadline and run.proc.poll() is None, "the log did not grow"
        time.sleep(0.05)
    run.proc.kill()
    run.proc.communicate(timeout=60)
    data = run.log.read_bytes()
    assert data.endswith(b"\n")
    trace = read_trace(run.log, 2)  # every line complete: t_ns,state,seq,w0,w1
    assert len(trace.state) >= 40 and (np.diff(trace.t_ns) >= 0).all()
    assert not list(tmp_path.glob("*.tmp.*"))


@needs_cc
def test_pty_makes_the_link_for_the_host_and_removes_it_at_the_end(tmp_path: Path, reaper) -> None:
    link = tmp_path / "fw"
    link.symlink_to("/dev/pts/999999")  # the stale link of an emulator that was killed: replaced
    run = EmulatorRun(reaper, tmp_path, ["--pty", str(link)], 3)
    target = os.readlink(link)
    assert target.startswith("/dev/pts/") and target != "/dev/pts/999999", target
    assert os.path.realpath(link) == target and os.path.exists(target)
    assert f"{link} -> {target}" in run.banner
    port = os.open(link, os.O_RDWR | os.O_NOCTTY)  # the host's end: the emulator's STATUS arrives
    try:
        tty.setraw(port)
        states = read_messages(port, lambda m: any(isinstance(x, StatusState) for x in m))
        assert any(isinstance(m, StatusState) and m.state == ReceiverState.DISARMED for m in states)
    finally:
        os.close(port)
    code, summary, trace = run.stop()
    assert code == 143 and len(trace.state) > 0
    assert not os.path.lexists(link)  # removed at the end
    assert sorted(p.name for p in tmp_path.iterdir()) == ["emulator.csv"]


@pytest.mark.parametrize("existing", ["file", "directory", "other-symlink"])
def test_pty_refuses_a_path_that_is_there_and_leaves_it(tmp_path: Path, existing: str) -> None:
    path = tmp_path / "fw"
    if existing == "file":
        path.write_text("keep me")
    elif existing == "directory":
        path.mkdir()
    else:
        path.symlink_to(tmp_path / "elsewhere")
    before = sorted(os.listdir(tmp_path))
    assert_exit_2(emulate("--pty", str(path), "--wheels", "3"), f"--pty {path}", "already exists")
    assert sorted(os.listdir(tmp_path)) == before
    assert existing != "file" or path.read_text() == "keep me"


def read_messages(fd: int, want, timeout_s: float = 30.0) -> list:
    """Messages (STATUS: their page) decoded from the pty master ``fd`` until ``want(messages)`` holds or the timeout."""
    decoder, messages = SerialStreamDecoder(), []
    deadline = time.monotonic() + timeout_s
    while not want(messages) and time.monotonic() < deadline:
        ready, _, _ = select.select([fd], [], [], 0.5)
        if ready:
            messages += [getattr(m, "page", m) for m in decoder.feed(os.read(fd, 4096))]
    return messages


@needs_cc
def test_the_emulator_answers_the_handshake_and_sends_status(tmp_path: Path, reaper) -> None:
    master, slave = os.openpty()
    tty.setraw(master)
    try:
        run = EmulatorRun(reaper, tmp_path, ["--serial", os.ttyname(slave)], 4, "--rate", "500",
                          "--scale", "0.002")
        states = read_messages(master, lambda m: any(isinstance(x, StatusState) for x in m))
        assert any(isinstance(m, StatusState) and m.state == ReceiverState.DISARMED for m in states)
        boot = next(m for m in states if isinstance(m, StatusState)).boot_id
        os.write(master, encode_serial_multiplexed(0, ControlSession(7, 0xABCD))
                 + encode_serial_multiplexed(0, ControlConfigA(7, 4, Mode.LIVE, 500_000))
                 + encode_serial_multiplexed(1, ControlConfigB(7, 40, 0.002)))
        answer = read_messages(master, lambda m: any(isinstance(x, StatusState) and x.session == 0xABCD
                                                     for x in m))
        echo_a = [m for m in answer if isinstance(m, StatusEchoA)]
        echo_b = [m for m in answer if isinstance(m, StatusEchoB)]
        assert echo_a and (echo_a[-1].version, echo_a[-1].wheels, echo_a[-1].rate_mhz) == (
            PROTOCOL_VERSION, 4, 500_000)
        assert echo_b and echo_b[-1].result == 0 and echo_b[-1].accel_step == 40
        assert echo_b[-1].scale == np.float32(0.002)
        assert {m.boot_id for m in answer if isinstance(m, StatusState)} == {boot}
        assert f"boot id 0x{boot:04x}" in run.banner  # the id it drew at its start
        # a host built for another scale is told so
        os.write(master, encode_serial_multiplexed(2, ControlSession(8, 0x1234))
                 + encode_serial_multiplexed(2, ControlConfigA(8, 4, Mode.LIVE, 500_000))
                 + encode_serial_multiplexed(3, ControlConfigB(8, 40, 0.01)))
        answer = read_messages(master, lambda m: any(isinstance(x, StatusEchoB) for x in m))
        assert [m for m in answer if isinstance(m, StatusEchoB)][-1].result & ConfigResult.SCALE
        code, summary, trace = run.stop()
        assert code == 143 and summary_counts(summary)["config_errors"] == 1
        assert summary_counts(summary)["tx frames"] >= 3
    finally:
        os.close(slave)
        os.close(master)


@needs_cc
@needs_socat
def test_the_emulator_keeps_ticking_when_the_port_goes_away(tmp_path: Path, reaper) -> None:
    a, b = tmp_path / "pa", tmp_path / "pb"
    socat = reaper.add(subprocess.Popen(["socat", f"pty,raw,echo=0,link={a}",
                                         f"pty,raw,echo=0,link={b}"], stderr=subprocess.DEVNULL))
    while not (a.exists() and b.exists()):
        assert socat.poll() is None
        time.sleep(0.02)
    run = EmulatorRun(reaper, tmp_path, ["--serial", str(a)], 3)
    socat.terminate()  # the pty's other side closes: EIO / hang-up on the emulator's side
    socat.wait(timeout=30)
    time.sleep(0.5)
    code, summary, trace = run.stop()
    counts = summary_counts(summary)
    assert code == 143, summary  # still running: a firmware's UART does not stop either
    assert counts["hangups"] >= 1 and counts["ticks"] == len(trace.state) > 0
