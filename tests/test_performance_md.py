"""tools/performance_md.py: the page it writes from the benchmarks' JSON has the structure of
the checked-in tools/PERFORMANCE.md (same sections, machine lines and table columns), its
figures come from the JSON it is given, and bad input is one line and exit 2."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import REPO, cli_env

TOOL = REPO / "tools" / "performance_md.py"
DATA = Path(__file__).parent / "data" / "perf"
SMALL = [DATA / "planner.json", DATA / "loop.json", DATA / "firstframe.json",
         DATA / "playback.json"]  # tiny real runs


def generate(*paths: Path | str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(TOOL), *map(str, paths)], env=cli_env(),
                          capture_output=True, text=True, timeout=60)


def structure(text: str) -> list[str]:
    """Headings, the keys of the machine lines and every table's header row, in order."""
    lines = text.splitlines()
    out = []
    for i, line in enumerate(lines):
        if line.startswith("#"):
            out.append(line)
        elif re.match(r"^- (date|machine|command): ", line):
            out.append(line.split(":", 1)[0])
        elif line.startswith("|---") and i > 0:
            out.append(lines[i - 1])
    return out


def test_the_checked_in_page_has_the_structure_the_generator_writes():
    proc = generate(*SMALL)
    assert proc.returncode == 0, proc.stderr
    checked_in = (REPO / "tools" / "PERFORMANCE.md").read_text()
    assert structure(proc.stdout) == structure(checked_in)
    assert len(structure(checked_in)) >= 16  # three sections, their tables: not an empty match
    assert "NOT met" not in checked_in and "commit" not in checked_in.lower()


def test_the_figures_are_the_jsons():
    planner = json.loads(SMALL[0].read_text())
    loop = json.loads(SMALL[1].read_text())
    text = generate(*SMALL).stdout
    for size in planner["sizes"]:
        assert re.search(rf"^\| {size['rows']} \| {size['waypoints']} \|", text, re.M), size["rows"]
    for first in planner["first_frame"]:
        shown = re.search(rf"^\| streamer/examples/table3.toml \| \d+ \| {first['rows']} \| ([0-9.]+) \|",
                          text, re.M)
        assert shown and float(shown[1]) == pytest.approx(first["first_frame_s"] * 1e3, rel=0.01)
    assert planner["machine"]["numpy"] in text and planner["utc"] in text
    assert "python3 tools/bench_loop.py " + " ".join(loop["argv"]) in text
    for run in loop["runs"]:
        assert f"| {run['loop']} |" in text
    for rate, q in loop["ratios"].items():  # the C floor loop's ratio, as the JSON has it
        shown = re.search(rf"^\| {rate} \| ([0-9.]+) \|", text.split("ours/cfloor tx p99")[1], re.M)
        assert shown and float(shown[1]) == pytest.approx(q["ours_over_cfloor_p99_tx"], rel=0.01)
    first = json.loads(SMALL[2].read_text())["processes"]
    for name in ("import_baseline", "plan", "stream_first_frame"):
        shown = re.search(rf"^\| {name} \| ([0-9.]+) \|", text, re.M)
        assert shown and float(shown[1]) == pytest.approx(first[name]["median_s"] * 1e3, rel=0.01)


def test_a_file_that_is_not_a_result_is_one_line_and_exit_2(tmp_path):
    bad = tmp_path / "notes.json"
    bad.write_text('{"tool": "something else"}')
    for path in (bad, tmp_path / "missing.json"):
        proc = generate(path)
        assert proc.returncode == 2 and proc.stdout == ""
        lines = proc.stderr.strip().splitlines()
        assert len(lines) == 1 and str(path) in lines[0] and "Traceback" not in proc.stderr
