"""``omnistream plot``: real PNGs from a mission and from a table; missing extra named."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from .helpers import EXAMPLES, REPO, assert_bad_input, run_cli
from .tools_support import require_matplotlib

require_matplotlib()
from matplotlib import image  # noqa: E402

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def png_size(path: Path) -> tuple[int, int]:
    """(width, height) from the IHDR chunk, read by hand."""
    data = path.read_bytes()
    assert data[:8] == PNG_SIGNATURE and data[12:16] == b"IHDR"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def assert_drawn(path: Path) -> None:
    """Not blank: plenty of non-white pixels and many colours (lines, text, markers)."""
    pixels = image.imread(path)[..., :3]
    ink = np.any(pixels < 0.95, axis=-1).mean()
    colours = np.unique((pixels * 255).astype(np.uint8).reshape(-1, 3), axis=0).shape[0]
    assert ink > 0.03 and colours > 50, (ink, colours)


def test_case_study_mission_plots_one_png(tmp_path: Path) -> None:
    out = tmp_path / "fig.png"
    proc = run_cli("plot", EXAMPLES / "table3.toml", "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert png_size(out) == (1500, 1300)
    assert_drawn(out)


def test_table_plots_split_figures(tmp_path: Path) -> None:
    table = tmp_path / "t3.npz"
    assert run_cli("plan", EXAMPLES / "table3.toml", "-o", table, "--rate", "200").returncode == 0
    proc = run_cli("plot", table, "-o", tmp_path / "fig.png", "--split")
    assert proc.returncode == 0, proc.stderr
    sizes = {"path": (800, 600), "heading": (1600, 600), "speed": (1600, 600),
             "posture": (1600, 600), "wheels": (1600, 600)}
    for name, size in sizes.items():
        out = tmp_path / f"fig_{name}.png"
        assert png_size(out) == size, name
        assert_drawn(out)
    assert not (tmp_path / "fig.png").exists()


def test_missing_matplotlib_names_the_extra(tmp_path: Path) -> None:
    shadow = tmp_path / "shadow" / "matplotlib"
    shadow.mkdir(parents=True)
    (shadow / "__init__.py").write_text("raise ImportError('No module named matplotlib')\n")
    out = tmp_path / "fig.png"
    env = {"PYTHONPATH": f"{shadow.parent}{os.pathsep}{REPO}"}
    proc = run_cli("plot", EXAMPLES / "table3.toml", "-o", out, env=env)
    assert_bad_input(proc, "matplotlib", "pip install 'omnistream[plot]'")
    assert not out.exists()


def test_corrupt_table_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04not really a zip")
    out = tmp_path / "fig.png"
    assert_bad_input(run_cli("plot", bad, "-o", out), "bad.npz")
    assert not out.exists()
