"""``omnistream demo``: the paper's case study, planned and dry-run streamed at 1 kHz."""

from __future__ import annotations

import re

from tests.helpers import run_cli


def test_demo_prints_the_report_and_lands_within_a_millimetre():
    proc = run_cli("demo", "--quiet")
    assert proc.returncode == 0, proc.stderr
    out = proc.stdout
    for needle in ("6 segments", "10705 rows", "at 1000 Hz", "lateness       p50", "bus load",
                   "CRC 0", "watchdog trips", "reason end of table", "pose error"):
        assert needle in out, (needle, out)
    error_mm = float(re.search(r"pose error\s+([0-9.]+) mm", out).group(1))
    assert error_mm < 1.0
    frames = int(re.search(r"frames sent\s+(\d+)", out).group(1))
    received = int(re.search(r"sim frames\s+(\d+) received", out).group(1))
    assert frames == received
    # the real-time pose is reported beside it (its size depends on this host's stalls)
    assert re.search(r"real time\s+[0-9.]+ mm, [0-9.]+ deg \(each setpoint held", out), out
    # buffered at 1 kHz on 1 Mbit/s: the sustained load (a row per tick, STATUS, FEEDBACK) is
    # well under the 50 % the verdict holds to; only this host's timing may degrade the verdict
    load = float(re.search(r"bus load\s+([0-9.]+) %", out).group(1))
    assert load < 50.0, out
    verdict = re.search(r"^verdict\s+(.*)$", out, re.M).group(1)
    assert verdict == "ok" or "bus load" not in verdict, verdict
