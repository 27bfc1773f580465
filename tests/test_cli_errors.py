"""Bad input across commands: one line naming the file/option, the field and the fix; exit 2."""

from __future__ import annotations

import pytest

from streamer.cli import main
from tests.helpers import EXAMPLES

MISSION = str(EXAMPLES / "fig2.toml")


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err
    return err[0]


@pytest.mark.parametrize("command", [["info"], ["export", "--format", "csv", "-o", "x.csv"]])
def test_a_mission_where_a_table_is_expected_says_so(command, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main([*command[:1], MISSION, *command[1:]]) == 2
    line = one_error_line(capsys)
    assert "is a mission file, not a setpoint table" in line and "omnistream plan" in line
    assert list(tmp_path.iterdir()) == []


def test_a_csv_where_a_table_is_expected_is_not_an_npz(tmp_path, capsys):
    bogus = tmp_path / "table.npz"
    bogus.write_text("t,x,y\n0,0,0\n")
    assert main(["info", str(bogus)]) == 2
    assert "not an .npz archive" in one_error_line(capsys)


@pytest.mark.parametrize("rate, words", [("0", "must be in"), ("-5", "must be in"),
                                         ("abc", "must be a number"), ("nan", "must be in"),
                                         ("30000", "must be in")])
def test_stream_rate_is_checked_like_plan_rate(rate, words, capsys):
    assert main(["stream", MISSION, "--dry-run", "--quiet", "--rate", rate]) == 2
    line = one_error_line(capsys)
    assert "--rate" in line and words in line and "(fix: " in line


def test_stream_without_any_link_names_the_options(capsys, monkeypatch, tmp_path):
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.canrc
    monkeypatch.chdir(tmp_path)  # no ./can.ini
    assert main(["stream", MISSION, "--quiet"]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert "no CAN interface given" in line and "--interface socketcan" in line
    assert "--serial" in line and "--dry-run" in line


def test_every_option_a_library_error_can_name_has_a_flag():
    from streamer.cli.common import FLAGS
    from streamer.errors import OPTION_NAMES, InputError
    assert set(FLAGS) == set(OPTION_NAMES)
    err = InputError("needs both {interface} and {channel}", option="dry_run",
                     fix="give {interface} socketcan")
    assert str(err) == "dry_run: needs both interface and channel (fix: give interface socketcan)"
    assert err.render(FLAGS) == ("--dry-run: needs both --interface and --channel "
                                 "(fix: give --interface socketcan)")
