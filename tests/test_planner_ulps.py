"""The planner gives the same table whatever the machine does with its last few ulps.

The arc-length table of a segment is split at the stationary points of its speed.  Found by an
eigenvalue solver, those points moved by a few ulps with the BLAS build (OPENBLAS_CORETYPE), one
of them fell an ulp below a regular break at u = 0.5, and a zero-width interval was given 0.109 m
of arc length: table3's x column stood still for 60 rows and then jumped.  These tests hold the
table to not depending on such ulps: perturbed split points, both BLAS settings in subprocesses,
the root finder and the small solver against independent oracles, and the table's self-check
against the defect it must catch.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from streamer.errors import InternalError
from streamer.mission import load_mission
from streamer.planner import ArcLengthPath, CubicBezier, plan_trajectory
from streamer.planner import bezier
from streamer.planner.posture import solve_small
from streamer.planner.tablecheck import check_samples, check_table
from streamer.table import TABLE_COLUMNS
from tests.helpers import EXAMPLES, REPO, cli_env
from tests.test_planner_trajectory import missions

TABLE3 = EXAMPLES / "table3.toml"
POSITIONS = ("x_m", "y_m")


def _rows(mission_path=TABLE3, rate_hz: float = 1000.0) -> dict[str, np.ndarray]:
    trajectory = plan_trajectory(load_mission(mission_path))
    return trajectory.sample_columns(trajectory.times_at_rate_s(rate_hz), TABLE_COLUMNS)


@pytest.fixture(scope="module")
def table3_rows() -> dict[str, np.ndarray]:
    return _rows()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(shifts=st.lists(st.floats(-1e-9, 1e-9), min_size=3, max_size=3),
       ulps=st.lists(st.integers(-4, 4), min_size=3, max_size=3))
def test_split_points_moved_by_up_to_1e_9_move_the_table_by_at_most_1e_9_m(
        table3_rows, monkeypatch, shifts, ulps):
    original = CubicBezier.speed_minima_u

    def perturbed(curve: CubicBezier) -> np.ndarray:
        roots = original(curve)
        # a shift in u, then a few ulps more: a point just beside a regular break (0.5) lands
        # on either side of it
        moved = [np.nextafter(r + d, np.inf if n > 0 else -np.inf) if n else r + d
                 for r, d, n in zip(roots.tolist(), shifts, ulps)]
        return np.array([r for r in moved if 0.0 < r < 1.0])

    monkeypatch.setattr(CubicBezier, "speed_minima_u", perturbed)
    rows = _rows()
    for name in POSITIONS:
        assert np.max(np.abs(rows[name] - table3_rows[name])) <= 1e-9, name


@pytest.mark.parametrize("points", [
    [0.5 - 2.0**-53, 0.5, 0.5 + 2.0**-52],   # three points within ulps of a regular break
    [0.25 + 1e-12, 0.25 + 3e-12],            # two within 1e-12 of each other, beside a break
    [1e-15, 1.0 - 1e-15],                    # next to both ends
], ids=["around-a-break", "pair", "ends"])
def test_split_points_near_breaks_give_strictly_increasing_breaks_and_a_monotone_inverse(
        monkeypatch, points):
    monkeypatch.setattr(CubicBezier, "speed_minima_u", lambda curve: np.array(points))
    mission = load_mission(TABLE3)
    for seg in plan_trajectory(mission).segments:
        path = seg.path
        widths = np.diff(path.u_breaks)
        assert widths.min() >= bezier.MIN_WIDTH_U
        assert np.all(np.diff(path.s_breaks_m) > 0.0)
        s = np.linspace(0.0, path.length_m, 200_001)
        assert np.all(np.diff(path.u_at(s)) >= 0.0)
        # each interval's arc length is that interval's own quadrature
        reference = path.arc_length_m(path.u_breaks)
        np.testing.assert_allclose(path.s_breaks_m, reference, rtol=0, atol=1e-12)


def test_the_arc_length_table_refuses_a_zero_width_interval_with_length():
    """The exact shape of the defect, built by hand: the check must name the interval."""
    curve = CubicBezier(np.array([[0.0, 0.0], [1.0, 0.5], [2.0, 0.5], [3.0, 0.0]]))
    good = ArcLengthPath.build(curve, inverse=False)
    u = np.insert(good.u_breaks, 1, good.u_breaks[1])          # a duplicate break ...
    s = np.insert(good.s_breaks_m, 1, good.s_breaks_m[1])
    s[2:] += 0.1                                               # ... given 0.1 m
    with pytest.raises(InternalError, match="interval 1 .*has 0.1"):
        ArcLengthPath(curve=curve, u_breaks=u, s_breaks_m=s).check()
    good.check()


@settings(max_examples=300, deadline=None)
@given(coef=st.lists(st.one_of(st.just(0.0), st.floats(1e-6, 10.0), st.floats(-10.0, -1e-6)),
                    min_size=4, max_size=4))
def test_sign_changes_agree_with_an_eigenvalue_root_finder(coef):
    """Oracle: numpy's companion-matrix roots, kept where the cubic changes sign in (0, 1)."""
    found = bezier.sign_changes_01(tuple(coef))
    poly = np.polynomial.Polynomial(coef)
    roots = poly.roots() if np.any(coef) else np.array([])
    real = np.sort(roots[np.abs(roots.imag) < 1e-9].real)
    expected = [r for r in real if 1e-6 < r < 1 - 1e-6
                and poly(r - 1e-6) * poly(r + 1e-6) < 0.0]
    for r in expected:  # every clear sign change is found, to a tight tolerance
        assert min((abs(r - f) for f in found), default=1.0) <= 1e-7, (coef, found, expected)
    for f in found:     # and every point found is a sign change
        assert poly(max(f - 1e-9, 0.0)) * poly(min(f + 1e-9, 1.0)) <= 0.0, (coef, f)


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_the_small_solver_agrees_with_lapack(seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(5, 5)) + 5.0 * np.eye(5)
    b = rng.normal(size=5)
    np.testing.assert_allclose(solve_small(a.tolist(), b.tolist()), np.linalg.solve(a, b),
                               rtol=1e-10, atol=1e-12)


def test_the_small_solver_refuses_a_singular_matrix():
    with pytest.raises(ZeroDivisionError):
        solve_small([[1.0, 2.0], [2.0, 4.0]], [1.0, 2.0])


_DUMP = """
import hashlib, json, sys
import numpy as np
from streamer.mission import load_mission
from streamer.planner import plan_trajectory
from streamer.table import TABLE_COLUMNS
out = {}
for path in sys.argv[1:]:
    tr = plan_trajectory(load_mission(path))
    rows = tr.sample_columns(tr.times_at_rate_s(1000.0), TABLE_COLUMNS)
    out[path] = {k: hashlib.sha256(np.ascontiguousarray(v).tobytes()).hexdigest()
                 for k, v in rows.items()}
print(json.dumps(out))
"""


def _digests(blas: dict[str, str | None]) -> dict[str, dict[str, str]]:
    env = cli_env()
    for key, value in blas.items():
        if value is None:
            env.pop(key, None)
        else:
            env[key] = value
    paths = [str(EXAMPLES / f"{name}.toml") for name in ("fig2", "table2", "table3")]
    proc = subprocess.run([sys.executable, "-c", _DUMP, *paths], env=env, cwd=REPO,
                          capture_output=True, text=True, timeout=300, check=True)
    return json.loads(proc.stdout)


def test_the_examples_tables_are_byte_identical_with_and_without_the_openblas_variables():
    with_vars = _digests({"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_L2_SIZE": "512"})
    without = _digests({"OPENBLAS_CORETYPE": None, "OPENBLAS_L2_SIZE": None})
    assert with_vars == without


# ----------------------------------------------------------------- the table's self-check

@pytest.mark.parametrize("name", ["fig2", "table2", "table3"])
@pytest.mark.parametrize("rate_hz", [100.0, 1000.0, 4000.0])
def test_correct_tables_pass_their_self_check(name, rate_hz):
    trajectory = plan_trajectory(load_mission(EXAMPLES / f"{name}.toml"))
    rows = trajectory.sample_columns(trajectory.times_at_rate_s(rate_hz), TABLE_COLUMNS)
    check_samples(rows["t_s"], trajectory.duration_s, rows, rows["segment"])


def _corrupted(rows: dict[str, np.ndarray], column: str, first: int, count: int
               ) -> dict[str, np.ndarray]:
    """The defect's shape: a column that stands still for ``count`` rows, then catches up."""
    bad = {k: v.copy() for k, v in rows.items()}
    bad[column][first:first + count] = bad[column][first - 1]
    return bad


@pytest.mark.parametrize("column, what", [("x_m", "position"), ("y_m", "position"),
                                          ("theta_rad", "posture")])
def test_a_column_that_stands_still_for_three_rows_fails_naming_segment_and_row(
        table3_rows, column, what):
    rows = table3_rows
    first = 4291
    bad = _corrupted(rows, column, first, 3)
    if column == "theta_rad":  # theta is constant there; make it move as omega says it does
        bad["omega_radps"] = bad["omega_radps"] + 0.5
        bad["theta_rad"] = bad["theta_rad"] + 0.5 * rows["t_s"]
        bad["theta_rad"][first:first + 3] = bad["theta_rad"][first - 1]
    segment = int(rows["segment"][first])
    with pytest.raises(InternalError, match=rf"{what} check in segment {segment} at row {first}"):
        check_samples(rows["t_s"], float(rows["t_s"][-1]), bad, rows["segment"])


def test_a_velocity_that_points_the_wrong_way_fails_the_direction_check(table3_rows):
    rows = {k: v.copy() for k, v in table3_rows.items()}
    k = 2000
    # turn the velocity of one row by 2 degrees, keeping its magnitude and the positions (a
    # change of more than tablecheck.RESOLVED of the speed looks like a kink between two rows)
    c, s = np.cos(np.radians(2.0)), np.sin(np.radians(2.0))
    vx, vy = rows["vx_mps"][k], rows["vy_mps"][k]
    rows["vx_mps"][k], rows["vy_mps"][k] = c * vx - s * vy, s * vx + c * vy
    with pytest.raises(InternalError, match="check in segment"):
        check_samples(rows["t_s"], float(rows["t_s"][-1]), rows, rows["segment"])


def test_a_failing_self_check_is_exit_1_with_one_line_asking_for_a_bug_report(
        monkeypatch, tmp_path, capsys):
    from streamer import cli
    from streamer.planner.trajectory import Trajectory
    sample = Trajectory.sample_columns

    def stuck(self, t_s, names):
        return _corrupted(sample(self, t_s, names), "x_m", 4291, 3)

    monkeypatch.setattr(Trajectory, "sample_columns", stuck)
    out = tmp_path / "t.npz"
    code = cli.main(["plan", str(TABLE3), "-o", str(out)])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 1
    assert len(err) == 1 and "internal error" in err[0] and "segment 1 at row 4291" in err[0]
    assert "report" in err[0]
    assert not out.exists() and list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("posture", ["cycloidal", "quintic"])
@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(data=st.data())
def test_random_missions_pass_the_self_check_at_100_and_1000_hz(posture, data):
    """No false alarm: missions with cusps, stops and fast turns (d up to 0.9) all pass."""
    mission = data.draw(missions(posture))
    trajectory = plan_trajectory(mission)
    for rate_hz in (100.0, 1000.0):
        rows = trajectory.sample_columns(trajectory.times_at_rate_s(rate_hz), TABLE_COLUMNS)
        check_table(trajectory, rate_hz, rows)
