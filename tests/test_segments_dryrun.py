"""Segments in the dry run: ``omnistream stream ... --dry-run --mode segments`` fits the table,
queues its pieces to the simulated base (the receiver's twin, rings of 16 pieces, on its own
clock) and the base evaluates them.  The three shipped examples (the case study among them) and a
4-wheel case study: every tick the base played within 1 LSB of the table's rows (measured by the
base, against the table), each once, in order, no hole, no underrun, and the report says so; a
stop mid-table is a STOP at once; segments need the native protocol and its handshake."""

from __future__ import annotations

import re
import subprocess
import sys

import numpy as np
import pytest

from streamer.cli.streaming import exit_code
from streamer.examples import path as example_path
from streamer.mission import load_mission
from streamer.session import LinkOptions, LoopOptions, PlaybackOptions, run_session
from streamer.tablebuild import build_table
from tests.helpers import cli_env
from tests.hoststream import StallOnce, sigint_self
from tests.segment_host import omni4_table


def dry_run(table, stall=None, **playback):
    return run_session(table, table.stream, LinkOptions(dry_run=True),
                       playback=PlaybackOptions(mode="segments", **playback), loop=LoopOptions(sleep_s=stall))


def check_played_as_the_rows(table, session) -> None:
    sim, seg = session.sim, session.segments
    assert exit_code(session) == 0 and session.result.error is None, session.result.error
    assert session.handshake.mode.name == "SEGMENTS" and seg is not None and session.buffered is None
    assert sim.segments and sim.rows_in_order and sim.ticks_applied == table.rows
    assert sim.row_error_lsb <= 1 and (sim.holes, sim.underruns, sim.watchdog_trips) == (0, 0, 0)
    # the base's own record, against the table: each tick it played, as the rows say within 1 LSB
    played = sim.applied_seq
    out = sim.tick_output_lsb[np.asarray(sim.tick_state) == 1]  # ARMED ticks
    assert played.tolist() == list(range(table.rows))
    exact = np.abs(out[:table.rows] - table.payload_lsb().astype(np.int64)).max(axis=1)
    ramp_in = int(np.argmax(exact <= 1))  # a table that starts at speed ramps in first
    assert (exact[ramp_in:] <= 1).all() and ramp_in <= 20
    assert seg.sent == seg.pieces and seg.resends == 0 and seg.refused == 0 and seg.underruns == 0
    assert seg.pieces * 40 < table.rows * table.n_wheels  # far fewer pieces than values


@pytest.mark.parametrize("name", ["fig2", "table2", "table3"])
def test_the_examples_play_as_segments_within_1_lsb(name):
    table, _ = build_table(load_mission(example_path(name)))
    session = dry_run(table)
    check_played_as_the_rows(table, session)


def test_the_case_study_on_4_wheels_plays_as_segments():
    table = omni4_table("table3")
    session = dry_run(table)
    check_played_as_the_rows(table, session)
    assert table.n_wheels == 4 and session.segments.pieces < table.rows / 100


def test_the_report_says_the_ticks_are_within_1_lsb(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "streamer", "stream", str(example_path("table2")),
                           "--dry-run", "--mode", "segments", "--quiet"], env=cli_env(),
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    assert "mode segments (supports live, buffered, segments)" in out
    line = next(x for x in out.splitlines() if x.startswith("sim segments"))
    assert re.search(r"813 ticks, each once, in order; every tick within 1 LSB of the row table "
                     r"\(largest difference [01] LSB\); holes 0, underruns 0", line), line
    assert re.search(r"^segments +\d+ pieces for 3 wheels x 813 ticks", out, re.M), out
    assert re.search(r"^pieces +sent (\d+) / \1, resends 0", out, re.M), out
    assert "verdict        ok" in out


def test_a_stop_mid_table_is_a_stop_at_once(tmp_path):
    table, _ = build_table(load_mission(example_path("table3")))
    stall = StallOnce(after_s=1.0, action=sigint_self)
    session = dry_run(table, stall)
    sim, seg = session.sim, session.segments
    assert exit_code(session) == 130 and session.result.stop_sent
    assert 500 < sim.ticks_applied < table.rows - 1000 and sim.rows_in_order  # stopped mid-table
    assert sim.row_error_lsb <= 1 and sim.stop_count == 3
    assert sim.largest_step_lsb <= sim.accel_step_lsb  # the ramp-out from its own output
    assert abs(seg.played + 1 - sim.ticks_applied) <= 20  # the host knew where the firmware was
    assert seg.queued_at_stop > 0


@pytest.mark.parametrize("args,words", [
    (("--mode", "segments", "--no-handshake"), "segments mode is agreed in the handshake"),
    (("--mode", "segments", "--protocol", "odrive"), "no ring of rows or pieces"),
])
def test_segments_need_the_native_handshake(args, words):
    proc = subprocess.run([sys.executable, "-m", "streamer", "stream", str(example_path("table2")),
                           "--dry-run", "--quiet", *args], env=cli_env(), capture_output=True,
                          text=True, timeout=300)
    assert proc.returncode == 2 and words in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and "Traceback" not in proc.stderr
