"""Outputs never destroy inputs: real FIFOs, symlinks, hard links, directories and device
nodes as ``-o``, examples without --force, temp files after signals and kill -9, stdout
closed early."""

from __future__ import annotations

import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path

import pytest

from streamer.fileio import TEMP_MARK, atomic_output, remove_stale_temps
from streamer.table import SetpointTable

from .helpers import EXAMPLES, assert_bad_input, cli_env, run_cli
from .tools_support import require_matplotlib

TABLE3 = EXAMPLES / "table3.toml"


@pytest.fixture(scope="module")
def table3_npz(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("tables") / "t.npz"
    proc = run_cli("plan", TABLE3, "-o", out)
    assert proc.returncode == 0, proc.stderr
    return out


def mission_copy(tmp_path: Path) -> Path:
    path = tmp_path / "m.toml"
    path.write_bytes(TABLE3.read_bytes())
    return path


def test_plan_export_plot_refuse_their_own_input(tmp_path: Path, table3_npz: Path) -> None:
    mission = mission_copy(tmp_path)
    before = mission.read_bytes()
    table = tmp_path / "t.npz"
    table.write_bytes(table3_npz.read_bytes())
    table_before = table.read_bytes()
    for args, victim in ((("plan", mission, "-o", mission), mission),
                         (("plot", mission, "-o", mission), mission),
                         (("export", table, "--format", "csv", "-o", table), table),
                         (("export", table, "--format", "bin", "-o", table), table),
                         (("info", table), None)):
        proc = run_cli(*args, cwd=tmp_path)
        if victim is None:
            assert proc.returncode == 0
            continue
        assert_bad_input(proc, str(victim), "input", "fix:")
    assert mission.read_bytes() == before and table.read_bytes() == table_before
    assert sorted(os.listdir(tmp_path)) == ["m.toml", "t.npz"]


def test_an_input_reached_through_a_symlink_or_a_hard_link_is_refused(tmp_path: Path) -> None:
    mission = mission_copy(tmp_path)
    before = mission.read_bytes()
    (tmp_path / "alias.npz").symlink_to(mission.name)
    os.link(mission, tmp_path / "hard.npz")
    for out in ("alias.npz", "hard.npz"):
        assert_bad_input(run_cli("plan", "m.toml", "-o", out, cwd=tmp_path), out, "input")
    # relative and absolute spellings of the same file are the same file
    assert_bad_input(run_cli("plan", mission, "-o", "./m.toml", cwd=tmp_path), "input")
    assert mission.read_bytes() == before
    assert (tmp_path / "alias.npz").is_symlink()


def test_plot_split_refuses_when_one_of_its_files_is_the_input(tmp_path: Path) -> None:
    mission = tmp_path / "fig_path.png"  # a mission that happens to have the name
    mission.write_bytes(TABLE3.read_bytes())
    proc = run_cli("plot", mission, "-o", tmp_path / "fig.png", "--split")
    if "matplotlib" in proc.stderr:
        require_matplotlib()  # skips (or fails where required) naming the fix
    assert_bad_input(proc, "fig_path.png", "input")
    assert mission.read_bytes() == TABLE3.read_bytes()
    assert sorted(os.listdir(tmp_path)) == ["fig_path.png"]


def test_directory_fifo_and_device_node_are_refused_and_left_as_they_are(tmp_path: Path) -> None:
    directory = tmp_path / "dir"
    directory.mkdir()
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    device = tmp_path / "null"
    try:
        os.mknod(device, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # what /dev/null is
    except PermissionError:
        device = None
    targets = [(directory, "directory"), (fifo, "FIFO"), (Path(f"{directory}/"), "directory")]
    if device is not None:
        targets.append((device, "device"))
    for target, word in targets:
        # a FIFO with no reader would block an open(): the timeout proves nothing opens it
        proc = run_cli("plan", TABLE3, "-o", target, timeout=60)
        assert_bad_input(proc, str(target).rstrip("/"), word, "fix:")
    assert stat.S_ISDIR(os.stat(directory).st_mode) and os.listdir(directory) == []
    assert stat.S_ISFIFO(os.stat(fifo).st_mode)
    if device is not None:
        assert stat.S_ISCHR(os.stat(device).st_mode)
    assert not [n for n in os.listdir(tmp_path) if TEMP_MARK in n]


def test_the_real_dev_full_is_refused_not_replaced() -> None:
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full")
    proc = run_cli("export", "nothing.npz", "--format", "csv", "-o", "/dev/full")
    assert_bad_input(proc, "/dev/full", "device")
    assert stat.S_ISCHR(os.stat("/dev/full").st_mode)


def test_a_symlink_is_written_through(tmp_path: Path, table3_npz: Path) -> None:
    real = tmp_path / "real" / "table.npz"
    real.parent.mkdir()
    real.write_bytes(b"old contents")
    link = tmp_path / "link.npz"
    link.symlink_to(real)
    dangling = tmp_path / "dangling.csv"
    dangling.symlink_to(tmp_path / "real" / "new.csv")
    assert run_cli("plan", TABLE3, "-o", link).returncode == 0
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert SetpointTable.load(real).rows == SetpointTable.load(table3_npz).rows
    proc = run_cli("export", table3_npz, "--format", "csv", "-o", dangling)
    assert proc.returncode == 0, proc.stderr
    written = (tmp_path / "real" / "new.csv").read_text().splitlines()
    assert dangling.is_symlink() and written[0].startswith("# units:") and written[1].startswith("t,x,y")
    # temporaries were made beside the real file, and none is left anywhere
    for d in (tmp_path, real.parent):
        assert not [n for n in os.listdir(d) if TEMP_MARK in n]


def test_examples_needs_force_to_replace_a_file(tmp_path: Path) -> None:
    edited = tmp_path / "m.toml"
    edited.write_text("# my edited mission\n")
    assert_bad_input(run_cli("examples", "table3", "-o", edited), "m.toml", "exists", "--force")
    assert edited.read_text() == "# my edited mission\n"
    assert_bad_input(run_cli("examples", "table3", "-o", tmp_path), "directory")
    proc = run_cli("examples", "table3", "-o", edited, "--force")
    assert proc.returncode == 0, proc.stderr
    assert edited.read_bytes() == TABLE3.read_bytes()
    fresh = tmp_path / "new.toml"
    assert run_cli("examples", "table2", "-o", fresh).returncode == 0  # a new file needs no flag
    assert fresh.read_bytes() == (EXAMPLES / "table2.toml").read_bytes()


def test_stale_temporaries_of_dead_processes_are_removed_live_ones_kept(tmp_path: Path) -> None:
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()  # a pid that existed and is gone
    target = tmp_path / "t.csv"
    stale = tmp_path / f".t.csv{TEMP_MARK}{dead.pid}-abc123"
    stale_other = tmp_path / f".table.npz{TEMP_MARK}{dead.pid}-x9"  # another output's
    live = tmp_path / f".t.csv{TEMP_MARK}{os.getpid()}-def456"  # this process: alive
    other = tmp_path / ".t.csv.something-else"
    users = tmp_path / f"notes{TEMP_MARK}{dead.pid}-1"  # not hidden: not ours
    for p in (stale, stale_other, live, other, users):
        p.write_bytes(b"x" * 1000)
    with atomic_output(target, "w") as fh:
        fh.write("data")
    assert target.read_text() == "data"
    assert not stale.exists() and not stale_other.exists()
    assert live.exists() and other.exists() and users.exists()
    assert remove_stale_temps(target) == []


def test_a_kill_9_mid_write_leaves_a_temporary_the_next_write_removes(tmp_path: Path) -> None:
    code = ("import sys, time; from streamer.fileio import atomic_output\n"
            "with atomic_output(sys.argv[1], 'w') as fh:\n"
            "    fh.write('half'); fh.flush(); print('writing', flush=True); time.sleep(60)\n")
    target = tmp_path / "out.txt"
    proc = subprocess.Popen([sys.executable, "-c", code, str(target)], env=cli_env(),
                            stdout=subprocess.PIPE, text=True)
    assert proc.stdout.readline().strip() == "writing"
    proc.kill()
    proc.wait()
    (left,) = [n for n in os.listdir(tmp_path)]
    assert left.startswith(f".out.txt{TEMP_MARK}{proc.pid}-")
    assert not target.exists()
    assert run_cli("examples", "table3", "-o", target).returncode == 0
    assert os.listdir(tmp_path) == ["out.txt"]


def big_mission(tmp_path: Path) -> Path:
    """Table 3 at 20 kHz, four times slower (quintic posture): ~860 000 rows, seconds to write."""
    text = TABLE3.read_text().replace("rate_hz = 1000", "rate_hz = 20000")
    text = text.replace('posture = "paper"', 'posture = "quintic"')
    for v in ("200", "165", "140", "110", "90"):
        text = text.replace(f"v = {v}\n", f"v = {int(v) / 4}\n")
    path = tmp_path / "big.toml"
    path.write_text(text)
    return path


@pytest.mark.slow
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_signal_mid_write_removes_the_temporary_and_exits_128_plus_n(tmp_path: Path,
                                                                       signum: int) -> None:
    mission = big_mission(tmp_path)
    out = tmp_path / "big.npz"
    proc = subprocess.Popen([sys.executable, "-m", "streamer", "plan", str(mission), "-o", str(out)],
                            env=cli_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True)
    seen = None
    while proc.poll() is None and seen is None:
        seen = next((n for n in os.listdir(tmp_path) if TEMP_MARK in n), None)
        time.sleep(0.001)
    assert seen is not None, "the write finished before the test saw its temporary"
    proc.send_signal(signum)
    stderr = proc.communicate(timeout=120)[1]
    if proc.returncode == 0:
        pytest.skip("the write completed before the signal was delivered")
    assert proc.returncode == 128 + signum, stderr
    assert "Traceback" not in stderr
    assert signal.Signals(signum).name in stderr or (signum == signal.SIGINT and "interrupted" in stderr)
    assert len(stderr.strip().splitlines()) == 1
    assert sorted(os.listdir(tmp_path)) == ["big.toml"]


def test_plan_piped_into_head_still_writes_the_table(tmp_path: Path) -> None:
    out = tmp_path / "t.npz"
    cmd = f"{sys.executable} -m streamer plan {TABLE3} -o {out} | head -2"
    proc = subprocess.run(["bash", "-o", "pipefail", "-c", cmd], env=cli_env(),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert len(proc.stdout.splitlines()) == 2
    assert "Traceback" not in proc.stderr
    # head may read everything before it exits; when it did not, one note says so
    assert len(proc.stderr.strip().splitlines()) <= 1
    assert SetpointTable.load(out).rows == 10705


def test_a_closed_stdout_is_one_note_and_the_work_is_done(tmp_path: Path) -> None:
    out = tmp_path / "t.npz"
    read_end, write_end = os.pipe()
    os.close(read_end)  # nobody will ever read: the first write breaks the pipe
    proc = subprocess.run([sys.executable, "-m", "streamer", "plan", str(TABLE3), "-o", str(out)],
                          env=cli_env(), stdout=write_end, stderr=subprocess.PIPE, text=True,
                          timeout=120)
    os.close(write_end)
    assert proc.returncode == 0, proc.stderr
    (line,) = proc.stderr.strip().splitlines()
    assert "broken pipe" in line and "Traceback" not in proc.stderr
    assert SetpointTable.load(out).rows == 10705


def test_dash_is_not_silently_a_file_named_dash(tmp_path: Path) -> None:
    for args in (("plan", TABLE3, "-o", "-"), ("examples", "table3", "-o", "-"), ("plan", TABLE3, "-o", "")):
        assert_bad_input(run_cli(*args, cwd=tmp_path), "-o")
    assert os.listdir(tmp_path) == []


def test_an_output_in_a_missing_directory_is_refused_before_planning(tmp_path: Path) -> None:
    out = tmp_path / "no" / "such" / "t.npz"
    assert_bad_input(run_cli("plan", TABLE3, "-o", out), str(out), "does not exist")
    assert os.listdir(tmp_path) == []
