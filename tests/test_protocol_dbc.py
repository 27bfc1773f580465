"""The generated DBC against the definition and the codec: cantools decodes every
CAN frame of a table to the table's physical values (within one LSB)."""

from __future__ import annotations

from pathlib import Path

from tests.tools_support import TEST_EXTRAS_FIX, require_module  # noqa: E402
require_module("cantools", TEST_EXTRAS_FIX)  # else the module skips naming the fix (CI: fails)
import cantools  # noqa: E402
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from firmware_protocol import (CAN_MESSAGES, DEFAULT_BASE_ID, DEFAULT_SCALE_RADPS_PER_LSB, Flag,
                               StopReason, encode_can_feedback, encode_can_frame, encode_can_stop,
                               encode_can_ticks)
from firmware_protocol.gen_dbc import build_database, dbc_text
from firmware_protocol.variants import variant_of

from .protocol_strategies import control_values, status_values

DBC = Path(__file__).resolve().parent.parent / "firmware_protocol" / "omnistream.dbc"
SCALE = DEFAULT_SCALE_RADPS_PER_LSB


@pytest.fixture(scope="module")
def db():
    return cantools.database.load_file(str(DBC))


def synthetic_table(rows: int, n_wheels: int) -> np.ndarray:
    """Sinusoids of different phase and frequency, reaching both int16 limits."""
    t = np.linspace(0.0, 1.0, rows)
    phase = np.arange(n_wheels) / n_wheels
    wave = np.sin(2 * np.pi * ((1 + np.arange(n_wheels)) * t[:, None] + phase))
    table = np.round(32767.5 * wave - 0.5).astype(np.int64)
    table[0, 0], table[1, -1] = -32768, 32767
    return np.clip(table, -32768, 32767).astype(np.int16)


@pytest.mark.parametrize("spec", CAN_MESSAGES, ids=lambda m: m.name)
def test_dbc_message_matches_the_definition(db, spec):
    message = db.get_message_by_name(spec.name)
    assert (message.frame_id, message.length, message.is_extended_frame) == \
        (DEFAULT_BASE_ID + spec.id_offset, spec.dlc, False)
    assert message.senders == [spec.sender]
    layouts = [("", spec.fields, 0)] if not spec.variants else [(f"{v.name}_", v.fields, 8) for v in spec.variants]
    expected = [prefix + n for prefix, fields, _ in layouts for f in fields for n in f.element_names()]
    expected += [spec.selector] if spec.variants else []
    assert sorted(s.name for s in message.signals) == sorted(expected)
    for prefix, fields, at in layouts:
        for field in fields:
            for name in field.element_names():
                signal = message.get_signal_by_name(prefix + name)
                assert (signal.start, signal.length, signal.byte_order, signal.is_signed) == \
                    (at, 8 * field.wire.size, "little_endian", field.wire.signed)
                assert signal.is_float == field.wire.is_float
                assert signal.scale == (SCALE if field.scaled else 1)
                assert signal.unit == (field.unit or None)
                at += 8 * field.wire.size


@pytest.mark.parametrize("n_wheels", [1, 3, 4, 5, 8])
def test_cantools_decodes_every_frame_of_a_table_to_its_values(db, n_wheels):
    table = synthetic_table(2000, n_wheels)
    flags = np.full(len(table), Flag.ENABLE, np.uint8)
    flags[-1] |= Flag.LAST
    ticks = encode_can_ticks(table, 0, flags)
    names = [db.get_message_by_frame_id(i).name for i in ticks.arbitration_ids]
    for row in range(ticks.rows):
        decoded = {}
        for arbitration_id, data in ticks.tick(row):
            decoded.update(db.decode_message(arbitration_id, data, decode_choices=False))
        physical = np.array([decoded[f"wheel{i}"] for i in range(n_wheels)])
        assert np.all(np.abs(physical - table[row] * SCALE) <= SCALE * (1 + 1e-9))
        assert decoded["seq"] == row and decoded["flags"] == flags[row]
    padding = [decoded[f"wheel{i}"] for i in range(n_wheels, 4 * (len(names) - 1))]
    assert padding == [0] * len(padding)
    assert names[-1] == "SYNC" and len(names) == (3 if n_wheels > 4 else 2)


def test_dbc_decoded_values_are_exactly_scaled_lsb(db):
    table = synthetic_table(500, 4)
    ticks = encode_can_ticks(table, 0, Flag.ENABLE)
    raw = np.array([[db.decode_message(0x100, ticks.tick(r)[0][1], scaling=False)[f"wheel{i}"]
                     for i in range(4)] for r in range(ticks.rows)])
    assert np.array_equal(raw, table)
    assert table.min() == -32768 and table.max() == 32767


@settings(deadline=None)
@given(st.sampled_from(list(StopReason)))
def test_stop_reason_decodes_to_its_name(reason):
    db = build_database()
    arbitration_id, data = encode_can_stop(reason)
    assert db.decode_message(arbitration_id, data)["reason"] == reason.name


@settings(deadline=None)
@given(st.lists(st.integers(-32768, 32767), min_size=1, max_size=8))
def test_feedback_frames_decode_in_cantools(wheels):
    db = build_database()
    decoded = {}
    for arbitration_id, data in encode_can_feedback(wheels):
        decoded.update(db.decode_message(arbitration_id, data))
    assert [round(decoded[f"wheel{i}"] / SCALE) for i in range(len(wheels))] == wheels


@settings(deadline=None)
@given(st.one_of(status_values, control_values))
def test_multiplexed_frames_decode_in_cantools(value):
    """Every STATUS page and CONTROL opcode, short CONTROL frames included (padded to the DBC length)."""
    db = build_database()
    name, variant = variant_of(value)
    arbitration_id, data = encode_can_frame(value)
    decoded = db.decode_message(arbitration_id, data.ljust(8, b"\0"), decode_choices=False)
    assert decoded[CAN_MESSAGES[arbitration_id - DEFAULT_BASE_ID].selector] == int(variant.code)
    assert {k: v for k, v in decoded.items() if k.startswith(variant.name + "_")} == \
        {f"{variant.name}_{f.name}": getattr(value, f.name) for f in variant.fields}


@pytest.mark.parametrize("base_id, scale", [(0x200, 0.005), (0x000, 0.1)])
def test_other_base_ids_and_scales(base_id, scale):
    db = cantools.database.load_string(dbc_text(base_id, scale), "dbc")
    assert db.get_message_by_name("SYNC").frame_id == base_id + 2
    assert db.get_message_by_name("SETPOINT_0_3").get_signal_by_name("wheel0").scale == scale


def test_checked_in_dbc_says_it_is_generated():
    text = DBC.read_text()
    assert "GENERATED" in text and "python -m firmware_protocol generate" in text
