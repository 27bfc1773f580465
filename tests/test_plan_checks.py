"""Checks made at plan time when the mission names them: protocol vs wheel count, controller
id lists vs wheels, native rate vs the watchdog; the paper's overshooting posture on request;
plan and info listings of big missions."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import firmware_protocol as fp
from streamer.errors import MissionError
from streamer.mission import parse_mission
from streamer.mission_checks import MIN_NATIVE_RATE_HZ

from .helpers import EXAMPLES, assert_bad_input, run_cli
from .tools_support import require_matplotlib

TABLE3 = EXAMPLES / "table3.toml"


def omni_mission(n_wheels: int, stream: str = "", rate_hz: float = 1000.0) -> str:
    angles = ", ".join(f"{360.0 * i / n_wheels:.6f}" for i in range(n_wheels))
    return f"""
[robot]
kind = "omni"
wheel_angles = [{angles}]
wheel_radius = 0.05
base_radius = 0.2
max_wheel_speed = 60
max_wheel_accel = 400
[stream]
rate_hz = {rate_hz}
{stream}
[[waypoints]]
x = 0
y = 0
v = 0
heading = 0
[[waypoints]]
x = 1
y = 0
v = 1
heading = 0
"""


def write(tmp_path: Path, text: str, name: str = "m.toml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_native_carries_one_to_eight_wheels_checked_at_plan_time(tmp_path: Path) -> None:
    nine = write(tmp_path, omni_mission(9, 'protocol = "native"'))
    proc = run_cli("plan", nine, "-o", tmp_path / "t.npz")
    assert_bad_input(proc, "stream.protocol", "native", f"1..{fp.MAX_WHEELS}", "9")
    assert not (tmp_path / "t.npz").exists()
    # the default protocol is native: the same refusal without naming it
    assert_bad_input(run_cli("plan", write(tmp_path, omni_mission(9), "d.toml"), "-o",
                             tmp_path / "t.npz"), "stream.protocol")
    eight = write(tmp_path, omni_mission(8, 'protocol = "native"'), "e.toml")
    assert run_cli("plan", eight, "-o", tmp_path / "t.npz").returncode == 0
    odrive9 = write(tmp_path, omni_mission(9, 'protocol = "odrive"'), "o.toml")
    assert run_cli("plan", odrive9, "-o", tmp_path / "t9.npz").returncode == 0


@pytest.mark.parametrize("protocol,key", [("odrive", "node_ids"), ("vesc", "controller_ids"),
                                          ("canopen", "node_ids")])
@pytest.mark.parametrize("count", [2, 4])
def test_id_lists_must_match_the_wheels(tmp_path: Path, protocol: str, key: str, count: int) -> None:
    ids = ", ".join(str(i + 1) for i in range(count))
    text = omni_mission(3, f'protocol = "{protocol}"\n[stream.{protocol}]\n{key} = [{ids}]')
    proc = run_cli("plan", write(tmp_path, text), "-o", tmp_path / "t.npz")
    assert_bad_input(proc, f"stream.{protocol}.{key}", f"{count} ids", "3 wheels")
    good = omni_mission(3, f'protocol = "{protocol}"\n[stream.{protocol}]\n{key} = [1, 2, 3]')
    assert parse_mission(good.encode()).stream.protocol == protocol


def test_a_wrong_id_list_of_another_protocol_is_still_refused() -> None:
    text = omni_mission(3, 'protocol = "native"\n[stream.odrive]\nnode_ids = [0, 1]')
    with pytest.raises(MissionError, match=r"stream\.odrive\.node_ids"):
        parse_mission(text.encode(), "m.toml")


def test_native_rate_must_feed_the_watchdog(tmp_path: Path) -> None:
    assert MIN_NATIVE_RATE_HZ == 2000.0 / fp.WATCHDOG_MS == 100.0
    slow = write(tmp_path, omni_mission(3, 'protocol = "native"', rate_hz=50.0))
    assert_bad_input(run_cli("plan", slow, "-o", tmp_path / "t.npz"), "stream.rate_hz",
                     f"{fp.WATCHDOG_MS} ms", "100 Hz")
    assert_bad_input(run_cli("plan", TABLE3, "-o", tmp_path / "t.npz", "--rate", "99"),
                     "--rate", "native", "100 Hz")
    assert run_cli("plan", TABLE3, "-o", tmp_path / "t.npz", "--rate", "100").returncode == 0
    # a controller protocol has no such watchdog: a slow table for it is fine
    odrive = write(tmp_path, omni_mission(3, 'protocol = "odrive"', rate_hz=50.0), "o.toml")
    assert run_cli("plan", odrive, "-o", tmp_path / "o.npz").returncode == 0


def overshooting_mission(tmp_path: Path) -> Path:
    """A 90 deg turn from rest over T = 2 S / v_g = 3.0 s, near the singular T = pi."""
    return write(tmp_path, """
[path]
posture = "paper"
[robot]
kind = "omni3"
wheel_radius = 0.05
base_radius = 0.20
max_wheel_speed = 60.0
max_wheel_accel = 400.0
[[waypoints]]
x = 0
y = 0
v = 0
heading = 0
theta = 0
[[waypoints]]
x = 1.5
y = 0
v = 1.0
heading = 0
theta = 1.5707963267948966
""", "over.toml")


def test_the_paper_posture_overshoot_is_refused_by_default_and_planned_on_request(tmp_path: Path) -> None:
    from streamer.table import SetpointTable
    mission = overshooting_mission(tmp_path)
    out = tmp_path / "o.npz"
    proc = run_cli("plan", mission, "-o", out)
    assert_bad_input(proc, "path.posture", "overshoots", "--allow-posture-overshoot")
    assert not out.exists()
    proc = run_cli("plan", mission, "-o", out, "--allow-posture-overshoot")
    assert proc.returncode == 0, proc.stderr
    (warning,) = proc.stderr.strip().splitlines()
    assert warning.startswith("omnistream: warning: segment 0") and "overshoots" in warning
    claimed = float(re.search(r"by ([0-9.]+) rad", warning).group(1))
    # independent check on the table itself: theta leaves [0, 90 deg] by what the warning says
    theta = SetpointTable.load(out).theta_rad
    excursion = max(float(theta.max()) - np.pi / 2, -float(theta.min()), 0.0)
    assert excursion == pytest.approx(claimed, rel=0.02)
    assert excursion > np.radians(10)


def test_stream_and_plot_take_the_overshoot_flag(tmp_path: Path) -> None:
    mission = overshooting_mission(tmp_path)
    proc = run_cli("stream", mission, "--dry-run", "--quiet", "--allow-posture-overshoot")
    assert proc.returncode == 0, proc.stderr
    assert "warning: segment 0" in proc.stderr
    assert_bad_input(run_cli("stream", mission, "--dry-run", "--quiet"), "overshoots")
    require_matplotlib()
    proc = run_cli("plot", mission, "-o", tmp_path / "o.png", "--allow-posture-overshoot")
    assert proc.returncode == 0 and "warning: segment 0" in proc.stderr


def many_segment_mission(tmp_path: Path, n: int = 20) -> Path:
    lines = ['[path]\nposture = "quintic"\n[robot]\nkind = "omni3"\nwheel_radius = 0.05\n'
             'base_radius = 0.2\nmax_wheel_speed = 60\nmax_wheel_accel = 400\n']
    for i in range(n + 1):
        v = 0 if i in (0, n) else 0.5 + 0.05 * (i % 7)  # segment speeds differ
        lines.append(f"[[waypoints]]\nx = {i}\ny = {0.3 * (i % 2)}\nv = {v}\nheading = 0\n")
    return write(tmp_path, "\n".join(lines), "many.toml")


def test_plan_and_info_summarise_big_missions_and_list_all_on_request(tmp_path: Path) -> None:
    mission = many_segment_mission(tmp_path)
    out = tmp_path / "t.npz"
    summary = run_cli("plan", mission, "-o", out)
    full = run_cli("plan", mission, "-o", out, "--segments", "all")
    assert summary.returncode == 0 and full.returncode == 0, summary.stderr + full.stderr
    seg_line = re.compile(r"^\s*(\d+)\s+\d+\.\d{4}\s", re.M)  # the S, T, ... table
    limit_line = re.compile(r"^\s*#(\d+)\s", re.M)            # the wheel limit table
    assert [int(m) for m in seg_line.findall(full.stdout)] == list(range(20))
    assert [int(m) for m in limit_line.findall(full.stdout)] == list(range(20))
    shown = [int(m) for m in seg_line.findall(summary.stdout)]
    assert len(shown) == 5 and shown == sorted(shown)
    assert [int(m) for m in limit_line.findall(summary.stdout)] == shown
    assert "15 of 20 segments not listed" in summary.stdout and "--segments all" in summary.stdout
    assert "total 20 segments" in summary.stdout
    # the shown ones are the worst: closest to a limit, speed or accel (60 rad/s, 400 rad/s^2)
    ratio = {int(i): max(float(w) / 60.0, float(a) / 400.0) for i, w, a in
             re.findall(r"^\s*#(\d+)\s+([0-9.]+)\s+\S+\s+w\d\s+([0-9.]+)", full.stdout, re.M)}
    assert len(ratio) == 20
    assert min(ratio[i] for i in shown) >= max(v for i, v in ratio.items() if i not in shown)
    info = run_cli("info", out)
    info_all = run_cli("info", out, "--segments", "all")
    assert len(re.findall(r"^segment \d+ ", info.stdout, re.M)) == 5
    assert len(re.findall(r"^segment \d+ ", info_all.stdout, re.M)) == 20
    pct = [int(p) for p in re.findall(r"peak wheel (\d+) % of its limit", info_all.stdout)]
    shown_pct = [int(p) for p in re.findall(r"peak wheel (\d+) % of its limit", info.stdout)]
    assert sorted(shown_pct) == sorted(pct)[-5:]


def test_plan_column_names_say_what_they_measure(tmp_path: Path) -> None:
    proc = run_cli("plan", TABLE3, "-o", tmp_path / "t.npz")
    header = proc.stdout.splitlines()[0]
    assert "body|omega|/(rad/s)" in header and "peak|w|" not in proc.stdout
    # the body column is the posture rate: Table 3 turns 30 -> 60 deg in segment 1 only
    rows = [ln.split() for ln in proc.stdout.splitlines()[1:7]]
    omega = [float(r[5]) for r in rows]
    assert omega[1] > 0.1 and all(w == 0.0 for k, w in enumerate(omega) if k != 1)
    # the speed law says itself what it is: the paper's, with its A of Eq. 23 (S = 3.39 m from
    # rest to 2 m/s: A = pi (2^2 - 0) / (4 S) = 0.926 m/s^2)
    assert header.endswith("speed law") and all(r[7] == "paper" for r in rows)
    assert "A = 0.9264 m/s^2" in proc.stdout.splitlines()[1]
    assert "wheel|w|/(rad/s)" in proc.stdout
