"""Generated files (DBC, C header, PROTOCOL.md) equal a fresh generation and say how
to regenerate them; the doc and the header carry what the definition says."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

from firmware_protocol import (CAN_MESSAGES, PROTOCOL_VERSION, SERIAL_MESSAGES, WATCHDOG_MS,
                               native_can_load)
from firmware_protocol.definition import MEANINGS
from firmware_protocol.generate import PACKAGE_DIR, REGENERATE_COMMAND, TARGETS, generate, stale_files

REPO = Path(__file__).resolve().parent.parent


def test_checked_in_files_equal_a_fresh_generation():
    assert stale_files() == []


@pytest.mark.parametrize("name", sorted(TARGETS))
def test_generated_files_say_so_with_the_command(name):
    head = "\n".join((PACKAGE_DIR / name).read_text().splitlines()[:4])
    assert "GENERATED" in head and REGENERATE_COMMAND in head


def test_check_detects_a_stale_file(tmp_path):
    generate(tmp_path)
    assert stale_files(tmp_path) == []
    header = tmp_path / "c" / "omni_protocol.h"
    header.write_text(header.read_text().replace("#define OMNI_WATCHDOG_MS 20", "#define OMNI_WATCHDOG_MS 50"))
    (tmp_path / "PROTOCOL.md").unlink()
    assert stale_files(tmp_path) == ["c/omni_protocol.h", "PROTOCOL.md"]


def test_check_command_exit_status():
    proc = subprocess.run([sys.executable, "-m", "firmware_protocol", "check"], cwd=REPO,
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr


def test_header_constants_match_the_definition():
    header = (PACKAGE_DIR / "c" / "omni_protocol.h").read_text()
    assert f"#define OMNI_PROTOCOL_VERSION {PROTOCOL_VERSION}\n" in header
    assert re.search(rf"#define OMNI_WATCHDOG_MS {WATCHDOG_MS}\b", header)
    for m in CAN_MESSAGES:
        assert re.search(rf"#define OMNI_CAN_OFFSET_{m.name} {m.id_offset}u\b", header)
        assert re.search(rf"#define OMNI_CAN_DLC_{m.name} {m.dlc}u\b", header)
    for m in SERIAL_MESSAGES:
        assert re.search(rf"#define OMNI_SERIAL_TYPE_{m.name} 0x{m.type_code:02X}u\b", header)
    assert "malloc" not in header and "#include <stdlib.h>" not in header


def test_doc_covers_every_frame_code_crc_and_the_busload():
    doc = (PACKAGE_DIR / "PROTOCOL.md").read_text()
    for m in CAN_MESSAGES:
        dlc = m.dlc if m.fixed_dlc else f"1..{m.dlc}"
        assert f"### {m.name} (id B+{m.id_offset}, DLC {dlc}," in doc
        for v in m.variants:
            assert f"#### {m.name} {v.name} ({m.selector} {int(v.code)}, {v.size} bytes)" in doc
    for m in SERIAL_MESSAGES:
        assert f"### Serial {m.name} (type 0x{m.type_code:02X}" in doc
    for enum_type, names in MEANINGS.items():
        for name in names:
            assert f"| {name} |" in doc, (enum_type, name)
    for vector in ("0xF4", "0x29B1", "0x1021", "0xFFFF", "0x07"):
        assert vector in doc
    load = native_can_load(4, 1000, 1_000_000)
    assert f"= {100 * load.load:.1f} %" in doc and "55 + 10n" in doc and "80 + 10n" in doc
