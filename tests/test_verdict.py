"""The verdict from what the firmware confirmed: ``ok`` only with exit 0 and every row confirmed
applied; ``failed`` whenever the exit code is not 0; ``degraded`` otherwise, naming the cause (a
count the firmware reported, a LAST row not confirmed, nothing that confirms, a dry run's pose
error above 1 mm)."""

from __future__ import annotations

from types import SimpleNamespace

import firmware_protocol as fp
from streamer.statusreader import FirmwareSummary
from streamer.segplay import SegmentReport
from streamer.verdict import account_of, firmware_account, judge
from tests.test_stream_session import stats_of

ROWS = 200


def summary(**kw) -> FirmwareSummary:
    base = dict(pages=300, state="DISARMED", errors=fp.ErrorFlag(0), applied=ROWS, final=True)
    base.update(kw)
    return FirmwareSummary(**base)


def word(account, code=0, sim=None) -> str:
    return judge(stats_of(), account, code=code, failure="x" if code else None, sim=sim).line()


def test_ok_only_when_the_firmware_confirmed_every_row_and_nothing_went_wrong():
    played = SimpleNamespace(last_confirmed=True)
    assert word(firmware_account(summary(), ROWS, buffered=played)).startswith("verdict        ok")
    for kw, cause in ((dict(holes=1), "1 rows held (holes)"), (dict(underruns=1), "1 underruns"),
                      (dict(watchdog_trips=1), "1 firmware watchdog trips"),
                      (dict(rx_errors=3), "3 frames or rows rejected"),
                      (dict(applied=199), "applied 199 of the 200 rows"),
                      (dict(final=False), "counts after the stop did not come"),
                      (dict(pages=0), "unconfirmed: no STATUS page came")):
        line = word(firmware_account(summary(**kw), ROWS, buffered=played))
        assert line.startswith("verdict        degraded") and cause in line, (kw, line)
    line = word(firmware_account(summary(), ROWS, buffered=SimpleNamespace(last_confirmed=False)))
    assert line.startswith("verdict        degraded") and "LAST row was not confirmed played" in line
    segments = SimpleNamespace(last_confirmed=False, end_what="the table's end (SEGMENT_END)")
    line = word(firmware_account(summary(), ROWS, buffered=segments))
    assert line.startswith("verdict        degraded") and "end (SEGMENT_END) was not confirmed" in line
    line = word(firmware_account(summary(), ROWS, baseline=False))
    assert "counts began after the first row" in line


def test_failed_whenever_the_exit_code_is_not_0_even_when_every_row_was_confirmed():
    line = word(firmware_account(summary(), ROWS, buffered=SimpleNamespace(last_confirmed=True)), code=1)
    assert line.startswith("verdict        failed (exit 1): x")


def test_a_dry_run_pose_error_above_1_mm_is_degraded():
    ok = firmware_account(summary(), ROWS)
    assert word(ok, sim=SimpleNamespace(pose_error_mm=0.4)).startswith("verdict        ok")
    line = word(ok, sim=SimpleNamespace(pose_error_mm=1.7))
    assert line.startswith("verdict        degraded") and "pose error 1.70 mm at the stop (above 1 mm)" in line


def test_a_segments_stream_is_judged_by_its_end_confirmed_like_a_buffered_one():
    """account_of takes the segments report as the ring the firmware played: its end not
    confirmed is degraded, naming SEGMENT_END; confirmed, ok."""
    no_frames = SimpleNamespace(count=0)
    reader = SimpleNamespace(summary=lambda after_ns: summary(), watch=None)

    def played(confirmed: bool):
        segments = SimpleNamespace(last_confirmed=confirmed, end_what=SegmentReport.end_what)
        play = SimpleNamespace(result=SimpleNamespace(rows=ROWS, ramp=no_frames, stop=no_frames),
                               buffered=None, segments=segments)
        return word(account_of(play, reader, handshake=object(), sim=None, protocol="native"))

    line = played(False)
    assert line.startswith("verdict        degraded") and "end (SEGMENT_END) was not confirmed" in line
    assert played(True).startswith("verdict        ok")
