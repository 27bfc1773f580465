"""The buffered-playback integration of tests/test_buffered_emulator.py on SocketCAN (vcan0):
``omnistream stream --interface socketcan`` against ``python -m firmware_protocol emulate --can``,
each in its own process.  Runs where tests/conftest.py finds vcan0 (this host, or the VM of
tools/vcan-vm, several times slower: content is asserted, never timing, and the leads are long)."""

from __future__ import annotations

import shutil

import pytest

pytest.importorskip("tests.vcan_support")

from tests.test_buffered_emulator import (check_100ms_stop, check_300ms_stop,  # noqa: E402,F401
                                          check_sigint, reaper, table)

pytestmark = [pytest.mark.vcan,
              pytest.mark.skipif(shutil.which("cc") is None, reason="no C compiler")]
VM_LEAD_MS = "250"  # as long as the 256-row ring allows at 1 kHz


def can_links(channel: str) -> tuple[list[str], list[str]]:
    return ["--can", channel], ["--interface", "socketcan", "--channel", channel]


def test_vcan_buffered_100ms_stop_changes_nothing_live_shows_the_hole(tmp_path, table, reaper,
                                                                      vcan_channel):
    check_100ms_stop(tmp_path, table, can_links(vcan_channel), reaper, lead_ms=VM_LEAD_MS)


def test_vcan_300ms_stop_past_a_100ms_lead_is_a_clean_underrun(tmp_path, table, reaper,
                                                                vcan_channel):
    check_300ms_stop(tmp_path, table, can_links(vcan_channel), reaper)


def test_vcan_sigint_with_a_full_ring_ramps_out_at_once(tmp_path, table, reaper, vcan_channel):
    check_sigint(tmp_path, table, can_links(vcan_channel), reaper, lead_ms=VM_LEAD_MS)
