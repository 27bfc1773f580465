"""``omnistream plot --feedback FILE.csv -o FIG.png``: a real PNG of a feedback log (a synthetic
one, and the log of a dry run with a motor lag and a larger wheel), its panels counted on the
figure, the image checked for ink and for each series' colour; bad input refused."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from streamer.feedback import CommandedPlan
from streamer.feedback.log import FeedbackLog
from streamer.feedback.logdata import load_feedback_log
from streamer.kinematics import Kinematics
from streamer.csvdump import table_csv as table_csv_text
from tests import feedback_synth as fs
from tests.tablemaker import circle_table
from tests.helpers import EXAMPLES, assert_bad_input, run_cli
from tests.test_plot import assert_drawn, png_size
from tests.tools_support import require_matplotlib

require_matplotlib()
from matplotlib import colors, image  # noqa: E402


@pytest.fixture(scope="module")
def log_path(tmp_path_factory) -> Path:
    """The log of the case study with a 30 ms lag and wheel 0 2 % large, per-wheel at 100 Hz."""
    table = fs.table3()
    plan, kin = CommandedPlan.from_table(table), Kinematics.from_robot(table.robot)
    fine_t, fine = fs.motor_response(plan, 0.03, {0: 1.02})
    store = fs.sample(fine_t, fine, 100.0, per_wheel=True, noise_radps=0.05)
    path = tmp_path_factory.mktemp("feedback") / "feedback.csv"
    log = FeedbackLog(path, store, plan, kin, lambda: fs.ORIGIN_NS).open()
    log.close()
    return path


@pytest.fixture(scope="module")
def dry_run_log(tmp_path_factory) -> Path:
    """``stream --dry-run --motor-lag-ms 30 --wheel-scale 0=1.02 --feedback-log``: the simulated
    base's FEEDBACK, read back by the streaming process as a controller's would be."""
    path = tmp_path_factory.mktemp("dry") / "feedback.csv"
    proc = run_cli("stream", EXAMPLES / "table2.toml", "--dry-run", "--quiet", "--motor-lag-ms",
                   "30", "--wheel-scale", "0=1.02", "--feedback-log", path)
    assert proc.returncode == 0, proc.stderr
    assert f"feedback log   {path}" in proc.stdout and "motor model    simulated base: lag 30 ms, " \
        "wheel 0 x 1.02" in proc.stdout, proc.stdout
    return path


@pytest.fixture(params=["synthetic", "dry run"])
def any_log(request, log_path, dry_run_log) -> Path:
    return log_path if request.param == "synthetic" else dry_run_log


def test_the_figure_has_a_speed_and_an_error_panel_per_wheel_and_the_path(any_log):
    from streamer.feedback.figure import feedback_figure
    data = load_feedback_log(any_log)
    assert data.n_wheels == 3 and len(data.meas_radps) > 100
    fig = feedback_figure(data)
    try:
        axes = fig.axes
        assert len(axes) == 2 * data.n_wheels + 1
        for wheel in range(data.n_wheels):
            speed, error = axes[2 * wheel], axes[2 * wheel + 1]
            assert speed.get_title().startswith(f"wheel {wheel}: commanded vs measured")
            assert [line.get_label() for line in speed.get_lines()] == ["commanded", "measured"]
            np.testing.assert_array_equal(speed.get_lines()[1].get_ydata(),
                                          data.meas_radps[:, wheel])
            assert error.get_title().startswith(f"wheel {wheel} error: rms")
            np.testing.assert_allclose(error.get_lines()[0].get_ydata(),
                                       data.meas_radps[:, wheel] - data.cmd_radps[:, wheel])
        path = axes[-1]
        assert path.get_title().startswith("path: plan vs odometry")
        labels = [line.get_label() for line in path.get_lines()]
        assert labels[:2] == ["plan", "odometry"]
        np.testing.assert_array_equal(path.get_lines()[1].get_xdata(), data.odometry[:, 0])
    finally:
        import matplotlib.pyplot as plt
        plt.close(fig)


def _has_colour(pixels: np.ndarray, name: str, min_pixels: int = 200) -> bool:
    want = np.array(colors.to_rgb(name))
    return int(np.count_nonzero(np.all(np.abs(pixels - want) < 0.06, axis=-1))) >= min_pixels


def test_plot_feedback_writes_a_png_with_every_series(any_log, tmp_path):
    out = tmp_path / "fig.png"
    proc = run_cli("plot", "--feedback", any_log, "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == f"wrote {out}"
    assert png_size(out) == (1600, 720)  # 16 x max(7, 2.4 x 3) in at 100 dpi
    assert_drawn(out)
    pixels = image.imread(out)[..., :3]
    for name in ("tab:blue", "tab:orange", "tab:red"):  # commanded / plan, measured, error
        assert _has_colour(pixels, name), name
    # the right third is the path panel: both paths are drawn there
    right = pixels[:, 2 * pixels.shape[1] // 3:]
    assert _has_colour(right, "tab:blue") and _has_colour(right, "tab:orange")


@pytest.mark.parametrize("extra,needle", [
    ((str(EXAMPLES / "table3.toml"),), "not with MISSION.toml|TABLE.npz"),
    (("--split",), "not with --split"),
    (("--rate", "100"), "not with --rate"),
])
def test_plot_feedback_draws_the_log_alone(log_path, tmp_path, extra, needle):
    proc = run_cli("plot", "--feedback", log_path, *extra, "-o", tmp_path / "f.png")
    assert_bad_input(proc, "--feedback", needle)
    assert not (tmp_path / "f.png").exists()


def test_plot_feedback_bad_inputs(log_path, tmp_path):
    fifo = tmp_path / "fifo.csv"
    os.mkfifo(fifo)
    assert_bad_input(run_cli("plot", "--feedback", fifo, "-o", tmp_path / "f.png"), "FIFO")
    table_csv = tmp_path / "table.csv"  # a setpoint table's CSV export is not a feedback log
    table_csv.write_text(table_csv_text(circle_table()))
    assert_bad_input(run_cli("plot", "--feedback", table_csv, "-o", tmp_path / "f.png"),
                     str(table_csv), "not a feedback log header")
    assert_bad_input(run_cli("plot", "--feedback", tmp_path / "missing.csv", "-o",
                             tmp_path / "f.png"), "missing.csv", "cannot be read")
    assert_bad_input(run_cli("plot", "--feedback", log_path, "-o", tmp_path / "f.pdf"), ".pdf")
    assert_bad_input(run_cli("plot", "--feedback", log_path, "-o", log_path), "input")
    assert_bad_input(run_cli("plot", "-o", tmp_path / "f.png"), "--feedback FILE.csv")
    assert not list(tmp_path.glob("f.*"))
