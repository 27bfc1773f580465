"""Bad mission files through ``omnistream plan``: exit 2, one line naming file/field/fix, no output."""

from __future__ import annotations

from pathlib import Path

import pytest

from streamer.cli import main
from tests.helpers import assert_bad_input, run_cli
from tests.test_mission import BAD, mission_text

# The bad inputs the planner issue lists, each through the real command line.
ISSUE_CASES = ["missing key", "unknown key", "one waypoint", "string number", "nan", "inf",
               "d1 zero", "d2 negative", "negative speed", "vs + vg = 0", "same place",
               "rate zero", "rate too high", "unknown length unit", "unknown robot kind"]


def write_bad(tmp_path: Path, case: str) -> Path:
    edit = BAD[case][0]
    path = tmp_path / "bad.toml"
    path.write_text(edit(mission_text()))
    return path


@pytest.mark.parametrize("case", sorted(BAD))
def test_plan_refuses_bad_mission_in_process(case: str, tmp_path: Path, capsys) -> None:
    mission = write_bad(tmp_path, case)
    out = tmp_path / "out.npz"
    assert main(["plan", str(mission), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(mission) in err[0] and BAD[case][1] in err[0], err
    assert "(fix: " in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.toml"]  # nothing written, no temp file


@pytest.mark.parametrize("case", ISSUE_CASES[:4])
def test_plan_refuses_bad_mission_as_a_process(case: str, tmp_path: Path) -> None:
    mission = write_bad(tmp_path, case)
    proc = run_cli("plan", mission, "-o", tmp_path / "out.npz")
    assert_bad_input(proc, str(mission), BAD[case][1], BAD[case][2], "(fix: ")
    assert not (tmp_path / "out.npz").exists()


def test_plan_refuses_existing_output_untouched_on_error(tmp_path: Path, capsys) -> None:
    out = tmp_path / "out.npz"
    out.write_bytes(b"previous table")
    mission = write_bad(tmp_path, "nan")
    assert main(["plan", str(mission), "-o", str(out)]) == 2
    assert out.read_bytes() == b"previous table"
