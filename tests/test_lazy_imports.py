"""Start fast: a command loads what it uses.  ``omnistream plan`` never imports the session, the
loop, the transports, the simulated base or the plotting module, nor the codec and receiver of
firmware_protocol; firmware_protocol hands out every public name on first use, from the module
that defines it.  Checked in fresh interpreters (``sys.modules`` after the command ran)."""

from __future__ import annotations

import ast
import importlib
import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.helpers import REPO, cli_env

NOT_ON_THE_PLAN_PATH = (
    "streamer.session", "streamer.loop", "streamer.buffered", "streamer.handshake", "streamer.sim",
    "streamer.plot", "streamer.transport", "streamer.protocols", "streamer.realtime",
    "streamer.sentlog", "streamer.statusreader", "firmware_protocol.codec",
    "firmware_protocol.receiver", "firmware_protocol.latch", "firmware_protocol.messages",
    "firmware_protocol.serial", "can", "serial", "matplotlib", "scipy", "cantools", "canopen")


def modules_after(code: str) -> set[str]:
    """The modules a fresh interpreter holds after running ``code`` (which must not print)."""
    script = f"{code}\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    proc = subprocess.run([sys.executable, "-c", script], cwd=REPO, env=cli_env(),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    return set(json.loads(proc.stdout.strip().splitlines()[-1]))


def loaded(modules: set[str], names: tuple[str, ...]) -> list[str]:
    return sorted(n for n in names if n in modules or any(m.startswith(n + ".") for m in modules))


def test_plan_loads_no_streaming_plotting_or_driver_module(tmp_path: Path) -> None:
    out = tmp_path / "t.npz"
    code = ("import contextlib, io\nfrom streamer.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            f"    assert main(['plan', 'streamer/examples/table3.toml', '-o', {str(out)!r}]) == 0")
    modules = modules_after(code)
    assert out.is_file()  # the command did its work
    assert "streamer.tablebuild" in modules and "firmware_protocol.definition" in modules
    assert loaded(modules, NOT_ON_THE_PLAN_PATH) == []


def test_the_command_line_parser_loads_no_command_body() -> None:
    modules = modules_after("from streamer.cli import build_parser\nbuild_parser()")
    assert loaded(modules, NOT_ON_THE_PLAN_PATH) == []


def test_a_stream_still_gets_its_modules_when_it_runs(tmp_path: Path) -> None:
    """The lazy imports happen: a dry run imports the session, the loop and python-can, and
    streams (exit 0)."""
    from tests.tablemaker import circle_table
    table = tmp_path / "circle.npz"
    circle_table(rows=31, rate_hz=100.0).save(table)
    code = ("import contextlib, io\nfrom streamer.cli import main\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            f"    assert main(['stream', {str(table)!r}, '--dry-run', '--quiet']) == 0")
    modules = modules_after(code)
    assert {"streamer.session", "streamer.loop", "streamer.sim", "can"} <= modules


def test_the_miss_policy_default_is_the_sessions() -> None:
    from streamer import defaults, session
    from streamer.cli import streaming
    assert defaults.MAX_SKIPPED_AUTO == session.AUTO == streaming.AUTO


def test_the_defaults_are_the_modules_defaults() -> None:
    from streamer import buffered, defaults, handshake, loop
    assert loop.DEFAULT_SPIN_NS == defaults.DEFAULT_SPIN_NS <= 100_000  # tens of microseconds
    assert buffered.DEFAULT_LEAD_MS == defaults.DEFAULT_LEAD_MS
    assert handshake.DEFAULT_HANDSHAKE_MS == defaults.DEFAULT_HANDSHAKE_MS


def type_checking_imports() -> dict[str, set[str]]:
    """firmware_protocol/__init__.py's ``if TYPE_CHECKING:`` imports: module -> names."""
    tree = ast.parse((REPO / "firmware_protocol" / "__init__.py").read_text())
    block = next(n for n in tree.body if isinstance(n, ast.If)
                 and isinstance(n.test, ast.Name) and n.test.id == "TYPE_CHECKING")
    return {n.module or "": {a.name for a in n.names} for n in block.body
            if isinstance(n, ast.ImportFrom)}


def test_firmware_protocol_names_for_the_type_checker_are_the_lazy_ones() -> None:
    import firmware_protocol as fp
    assert type_checking_imports() == {m: set(names) for m, names in fp._EXPORTS.items()}
    assert sorted(fp.__all__) == sorted(n for names in fp._EXPORTS.values() for n in names)
    assert len(fp.__all__) == len(set(fp.__all__)) > 50


def test_every_firmware_protocol_name_is_its_modules_object() -> None:
    import firmware_protocol as fp
    for module, names in fp._EXPORTS.items():
        source = importlib.import_module(f"firmware_protocol.{module}")
        for name in names:
            assert getattr(fp, name) is getattr(source, name), name
    assert set(fp.__all__) <= set(dir(fp))
    with pytest.raises(AttributeError, match="no attribute 'no_such_name'"):
        fp.no_such_name  # noqa: B018


def test_importing_firmware_protocol_loads_only_what_is_used() -> None:
    modules = modules_after("from firmware_protocol import MAX_BASE_ID")
    assert "firmware_protocol.definition" in modules
    assert loaded(modules, ("firmware_protocol.codec", "firmware_protocol.receiver",
                            "firmware_protocol.messages", "firmware_protocol.serial")) == []
