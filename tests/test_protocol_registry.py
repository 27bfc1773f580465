"""One protocol descriptor: a protocol written in a temporary module and named by one registry
entry is read from a mission's ``[stream.<name>]``, listed by ``--protocol``'s help, and dry-run
end to end (the simulated base decodes it because its entry says it speaks to the native
receiver); nothing else of the program is changed for it.  And the shipped entries are what
the rest of the program reads."""

from __future__ import annotations

import contextlib
import io
import re
import sys
import textwrap
from pathlib import Path

import pytest

from streamer.cli import build_parser, main
from streamer.errors import InputError, MissionError
from streamer.mission import parse_mission
from streamer.protocolconf import PROTOCOLS, ProtocolEntry
from tests.tablemaker import ROBOT_TOML
from tests.tools_support import require_module

MODULE = "omnistream_test_twin_protocol"
SOURCE = textwrap.dedent('''
    """A test protocol: the native frames under another name, with a [stream.twin] table."""
    from dataclasses import dataclass

    from streamer.protocols.native import NativeAdapter


    @dataclass(frozen=True)
    class TwinConfig:
        side: str = "none"


    def parse(t):
        cfg = TwinConfig(side=t.choice("side", ("none", "left", "right"), "none"))
        t.finish()
        return cfg


    class TwinAdapter(NativeAdapter):
        name = "twin"
        built = []

        def __init__(self, table, transport_kind, stream):
            super().__init__(table, transport_kind, stream)
            TwinAdapter.built.append((transport_kind, stream.config))
''')


@pytest.fixture
def twin(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    (tmp_path / f"{MODULE}.py").write_text(SOURCE)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, MODULE, raising=False)
    entry = ProtocolEntry("twin", MODULE, "TwinAdapter", "TwinConfig", "parse",
                          transports=("can", "serial"), native_receiver=True)
    monkeypatch.setitem(PROTOCOLS, "twin", entry)
    return entry


def mission_text(stream: str) -> str:
    return ROBOT_TOML.format(extra="") + "\n" + stream


def test_a_registered_protocol_is_read_from_the_mission(twin: ProtocolEntry) -> None:
    m = parse_mission(mission_text('[stream]\nprotocol = "twin"\n[stream.twin]\nside = "left"\n')
                      .encode(), "twin.toml")
    assert m.stream.protocol == "twin" and m.stream.config == twin.config_class()(side="left")
    with pytest.raises(MissionError, match=r"twin\.toml: stream\.twin\.side: unknown value"):
        parse_mission(mission_text('[stream.twin]\nside = "up"\n').encode(), "twin.toml")


def test_a_registered_protocol_is_in_the_command_line_help(twin: ProtocolEntry) -> None:
    stream = build_parser()._subparsers._group_actions[0].choices["stream"]  # type: ignore[union-attr]
    assert "native | odrive | vesc | canopen | twin" in stream.format_help()


def test_a_registered_protocol_dry_runs_end_to_end(twin: ProtocolEntry, tmp_path: Path) -> None:
    path = tmp_path / "twin.toml"
    path.write_text(mission_text('[stream]\nprotocol = "twin"\nrate_hz = 200\n'
                                 '[stream.twin]\nside = "right"\n'))
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = main(["stream", str(path), "--dry-run", "--quiet"])
    text = out.getvalue()
    assert code == 0, text
    adapter = sys.modules[MODULE].TwinAdapter
    assert adapter.built == [("can", twin.config_class()(side="right"))]  # its config reached it
    assert "protocol twin" in text and re.search(r"mode buffered", text), text
    rows = int(re.search(r"rows sent\s+(\d+) / (\d+)", text).group(2))  # type: ignore[union-attr]
    # what stays true on a loaded machine (a late STOP may trip the simulated watchdog after LAST)
    assert f"played on its own clock: {rows} rows, each once, in order" in text, text


def test_a_dry_run_of_a_protocol_the_simulated_base_cannot_decode_is_bad_input(
        twin: ProtocolEntry, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import dataclasses
    monkeypatch.setitem(PROTOCOLS, "twin", dataclasses.replace(twin, native_receiver=False))
    path = tmp_path / "twin.toml"
    path.write_text(mission_text('[stream]\nprotocol = "twin"\n'))
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        assert main(["stream", str(path), "--dry-run", "--quiet"]) == 2
    assert "simulated base speaks the native protocol only" in err.getvalue()


def test_without_its_registry_entry_the_protocol_is_unknown() -> None:
    with pytest.raises(MissionError, match=r"stream\.protocol: unknown value 'twin'"):
        parse_mission(mission_text('[stream]\nprotocol = "twin"\n').encode(), "twin.toml")
    from streamer.protocolconf import protocol_entry
    with pytest.raises(InputError, match="not available"):
        protocol_entry("twin")


def test_the_shipped_entries_name_modules_that_hold_what_they_say() -> None:
    for name, entry in PROTOCOLS.items():
        if name == "canopen":
            require_module("canopen", "pip install '.[canopen]'")
        assert entry.adapter_class().name == name
        cls = entry.config_class()
        assert (cls is None) == (entry.parse is None) == (entry.ids_key is None) == entry.native_receiver
        if cls is not None:
            assert hasattr(cls(), entry.ids_key)  # type: ignore[arg-type]
        assert (entry.feedback is None) or callable(entry._get(entry.feedback))


def test_the_documents_list_the_registry_protocols() -> None:
    from streamer.protocolconf import names_help
    repo = Path(__file__).resolve().parent.parent
    readme = re.search(r'^protocol = "native" +# (.*)$', (repo / "README.md").read_text(), re.M)
    assert readme is not None and readme.group(1) == names_help()
    controllers = " | ".join(n for n, e in PROTOCOLS.items() if not e.native_receiver)
    title = (repo / "streamer" / "protocols" / "CONTROLLERS.md").read_text().splitlines()[0]
    assert title.endswith(f"`--protocol {controllers}`"), title
