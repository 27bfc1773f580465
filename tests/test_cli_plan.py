"""``omnistream plan``: the real command in a subprocess (planner columns, summary, bad input)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from tests.helpers import EXAMPLES, assert_bad_input, run_cli

COLUMNS = ("t", "x", "y", "theta", "vx", "vy", "omega", "vx_body", "vy_body")


def test_plan_table3_writes_columns_and_prints_summary(tmp_path):
    out = tmp_path / "out.npz"
    proc = run_cli("plan", EXAMPLES / "table3.toml", "-o", out)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    segment_lines = [ln for ln in lines if ln.split() and ln.split()[0].isdigit()]
    assert [int(ln.split()[0]) for ln in segment_lines] == [0, 1, 2, 3, 4, 5]
    assert segment_lines[4].split()[1:3] == ["1.0000", "1.0000"]  # the straight 100 cm at 110->90 cm/s
    with np.load(out, allow_pickle=False) as table:
        meta = json.loads(str(table["meta"]))
        rows = meta["rows"]
        assert rows == math.ceil(meta["duration_s"] * 1000) + 1
        for name in COLUMNS:
            assert table[name].shape == (rows,) and table[name].dtype == np.float64
        assert table["t"][1] == pytest.approx(1e-3)
        assert (table["x"][-1], table["y"][-1]) == pytest.approx((8.0, 4.0))


@pytest.mark.parametrize("rate", ["0", "-5", "20001", "nan", "fast"])
def test_bad_rate_is_refused_naming_the_option(tmp_path, rate):
    out = tmp_path / "out.npz"
    proc = run_cli("plan", EXAMPLES / "table3.toml", "-o", out, "--rate", rate)
    assert_bad_input(proc, "--rate")
    assert not out.exists()
