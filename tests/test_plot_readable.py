"""Plots a roboticist can read: waypoints numbered from 0, segment boundaries on the time
panels, wheel panels scaled to the data with the limit as a line, curvature 1/R, and
``--scale-time`` honoured."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from streamer.mission import load_mission, parse_mission
from streamer.plot import (LIMIT_IN_VIEW, data_from_mission, data_from_table, panel_curvature,
                           panel_path, panel_speed, panel_wheel_speed, pyplot)
from streamer.table import SetpointTable
from streamer.tablebuild import build_table

from .helpers import EXAMPLES, run_cli
from .tools_support import require_matplotlib

require_matplotlib()
TABLE3 = EXAMPLES / "table3.toml"


@pytest.fixture(scope="module")
def table3_data():
    return data_from_mission(load_mission(TABLE3), 200.0)


def axes():
    plt = pyplot()
    fig, ax = plt.subplots()
    return plt, fig, ax


def test_waypoints_are_numbered_from_zero_on_the_path(table3_data) -> None:
    plt, fig, ax = axes()
    panel_path(ax, table3_data)
    labels = [t.get_text() for t in ax.texts]
    plt.close(fig)
    assert labels == [str(i) for i in range(7)]


def test_time_panels_mark_each_waypoint_time(table3_data) -> None:
    mission = load_mission(TABLE3)
    _, report = build_table(mission, rate_hz=200.0)
    expected = [s.t0_s for s in report.trajectory.segments] + [report.duration_s]
    assert np.allclose(table3_data.boundaries_s, expected)
    plt, fig, ax = axes()
    panel_speed(ax, table3_data)
    vertical = sorted(float(ln.get_xdata()[0]) for ln in ax.get_lines()
                      if len(set(np.atleast_1d(ln.get_xdata()))) == 1 and len(ln.get_xdata()) == 2)
    labels = [t.get_text() for t in ax.texts]
    plt.close(fig)
    assert np.allclose(vertical, expected) and labels == [str(i) for i in range(7)]


def test_curvature_is_one_over_the_radius_and_zero_on_straights(table3_data) -> None:
    mission = load_mission(TABLE3)
    _, report = build_table(mission, rate_hz=200.0)
    samples = report.trajectory.sample(table3_data.t_s)
    moving = samples.speed_mps > 1e-9
    kappa = table3_data.curvature_per_m
    assert np.all(np.isfinite(kappa[moving]))
    curved = moving & np.isfinite(samples.curvature_radius_m)
    assert np.allclose(kappa[curved] * samples.curvature_radius_m[curved], 1.0)
    # segment 4, (1000, 425) -> (900, 425) cm with heading 180 at both ends, is straight
    straight = moving & (samples.segment == 4)
    assert straight.any() and np.allclose(kappa[straight], 0.0, atol=1e-9)
    # an independent estimate from the table's velocities (finite differences) agrees
    table, _ = build_table(mission, rate_hz=200.0)
    from_table = data_from_table(table, "t.npz").curvature_per_m
    inside = moving & (np.abs(kappa) < 5) & np.isfinite(from_table)
    inside[:5] = inside[-5:] = False
    joints = np.isin(np.arange(table.rows), np.searchsorted(table.t_s, table3_data.boundaries_s))
    inside &= ~(joints | np.roll(joints, 1) | np.roll(joints, -1))
    assert np.median(np.abs(from_table[inside] - kappa[inside])) < 0.02
    plt, fig, ax = axes()
    panel_curvature(ax, table3_data)
    assert ax.get_yscale() == "linear"
    plt.close(fig)


def wheel_axes(data):
    plt, fig, ax = axes()
    panel_wheel_speed(ax, data)
    top = ax.get_ylim()[1]
    limit_lines = [ln for ln in ax.get_lines()
                   if np.allclose(np.abs(ln.get_ydata()), data.max_wheel_speed_radps)]
    note = ax.get_title()
    plt.close(fig)
    return top, limit_lines, note


def test_wheel_panel_draws_the_limit_when_it_is_near_the_data(table3_data) -> None:
    peak = float(np.max(np.abs(table3_data.wheel_radps)))
    assert table3_data.max_wheel_speed_radps <= LIMIT_IN_VIEW * peak
    top, limits, note = wheel_axes(table3_data)
    assert len(limits) == 2 and table3_data.max_wheel_speed_radps < top
    assert f"{100 * peak / 60:.0f} %" in note


def test_wheel_panel_is_scaled_to_the_data_when_the_limit_is_far(tmp_path: Path) -> None:
    text = TABLE3.read_text().replace("max_wheel_speed = 60.0", "max_wheel_speed = 6000.0")
    data = data_from_mission(parse_mission(text.encode(), "far.toml"), 200.0)
    peak = float(np.max(np.abs(data.wheel_radps)))
    top, limits, note = wheel_axes(data)
    assert peak < top < 1.2 * peak  # the data fill the panel
    assert limits == [] and "off this scale" in note and "6000" in note


def test_scale_time_is_honoured(tmp_path: Path) -> None:
    text = TABLE3.read_text().replace("max_wheel_speed = 60.0", "max_wheel_speed = 30.0")
    mission = parse_mission(text.encode(), "tight.toml")
    plain = data_from_mission(mission, 200.0)
    stretched = data_from_mission(mission, 200.0, scale_time=True)
    table, report = build_table(mission, rate_hz=200.0, scale_time=True)
    assert report.stretched and stretched.t_s[-1] == table.t_s[-1] > plain.t_s[-1]
    assert np.max(np.abs(stretched.wheel_radps)) <= 30.0 < np.max(np.abs(plain.wheel_radps))
    assert "--scale-time" in stretched.title
    path = tmp_path / "tight.toml"
    path.write_text(text)
    proc = run_cli("plot", path, "-o", tmp_path / "fig.png", "--scale-time", "--rate", "200")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "fig.png").stat().st_size > 10_000


def test_a_table_plot_keeps_the_boundaries(tmp_path: Path) -> None:
    out = tmp_path / "t.npz"
    assert run_cli("plan", TABLE3, "-o", out, "--rate", "200").returncode == 0
    data = data_from_table(SetpointTable.load(out), str(out))
    table = SetpointTable.load(out)
    assert np.allclose(data.boundaries_s, [s.t0_s for s in table.segments]
                       + [table.planned_duration_s])
