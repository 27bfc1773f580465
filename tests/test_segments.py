"""Polynomial segments in Python: the piece format, the exact 32-bit evaluation (against the real
polynomial it approximates), the fitter on the examples and on rough payloads, tick-by-tick playback,
and machine independence."""

from __future__ import annotations

import json
import subprocess
import sys
from fractions import Fraction

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from firmware_protocol.segments import (OUT_SHIFT, Piece, SegmentError, SegmentOverflow, SegmentPlayer,
                                        WheelCursor, body_words, eval_words, head_fields, parse_body,
                                        piece_from_words, piece_values)
from streamer.mission import load_mission
from streamer.segments import fit_payload
from streamer.tablebuild import build_table
from tests.helpers import EXAMPLES, REPO, cli_env

EXAMPLE_NAMES = ("fig2", "table2", "table3")


@pytest.fixture(scope="module")
def payloads() -> dict[str, np.ndarray]:
    return {name: build_table(load_mission(EXAMPLES / f"{name}.toml"))[0].payload_lsb()
            for name in EXAMPLE_NAMES}


@pytest.fixture(scope="module")
def fits(payloads):
    return {name: fit_payload(p) for name, p in payloads.items()}


# --------------------------------------------------------------------------- the format

pieces = st.builds(
    lambda length, coeffs, shifts: Piece(length, tuple(coeffs), tuple(shifts[:len(coeffs) - 1])),
    st.integers(1, 0x7FFF), st.lists(st.integers(-2**31, 2**31 - 1), min_size=1, max_size=4),
    st.lists(st.integers(0, 31), min_size=3, max_size=3))


@settings(max_examples=200, deadline=None)
@given(piece=pieces)
def test_a_piece_round_trips_through_its_words(piece: Piece) -> None:
    words = piece.words()
    assert all(0 <= w < 2**32 for w in words) and len(words) == 2 + piece.degree
    assert head_fields(words[0]) == (piece.length, piece.degree, piece.shifts)
    assert piece_from_words(list(words) + [7, 7]) == (piece, len(words))


@pytest.mark.parametrize("length,coeffs,shifts,match", [
    (0, (1,), (), "length"), (0x8000, (1,), (), "length"), (5, (), (), "coefficients"),
    (5, (1, 2, 3, 4, 5), (1, 1, 1, 1), "coefficients"), (5, (1, 2), (), "shift"),
    (5, (2**31, 0), (0,), "int32"), (5, (1, 2), (32,), "shifts"),
])
def test_bad_pieces_are_refused(length, coeffs, shifts, match) -> None:
    with pytest.raises(SegmentError, match=match):
        Piece(length, coeffs, shifts)


def exact_polynomial(piece: Piece, u: int) -> Fraction:
    """The real polynomial the fixed-point piece stands for: a_j = C_j / 2^S_j (S_0 = 14, S_j =
    S_(j-1) + k_j), minus the 1/2 folded into C_0 for the rounding."""
    scale, total = OUT_SHIFT, Fraction(0)
    for j, c in enumerate(piece.coeffs):
        if j:
            scale += piece.shifts[j - 1]
        total += Fraction(c, 2 ** scale) * u ** j
    return total - Fraction(1, 2)


@settings(max_examples=150, deadline=None)
@given(piece=pieces)
def test_the_32_bit_evaluation_is_the_real_polynomial_rounded_or_an_overflow(piece: Piece) -> None:
    try:
        values = piece_values(piece)
    except SegmentOverflow:
        return
    for u in sorted({0, 1, piece.length // 2, piece.length - 1} & set(range(piece.length))):
        real = exact_polynomial(piece, u)
        # floor shifts lose less than 1 unit of each level's scale; times u^(j-1), summed
        slack = sum(Fraction(u ** (j - 1), 2 ** (OUT_SHIFT + sum(piece.shifts[:j - 1])))
                    for j in range(1, piece.degree + 1))
        expected = [int(np.clip(np.floor(float(real - slack + Fraction(1, 2))), -32768, 32767)),
                    int(np.clip(np.floor(float(real + Fraction(1, 2))), -32768, 32767))]
        assert expected[0] <= values[u] <= expected[1], (u, values[u], expected)
        assert eval_words(piece.words(), u) == values[u]


def test_an_overflow_is_found_at_its_tick() -> None:
    # h1 = C1 = 2^20 and u up to 2^12: h1 * u reaches 2^31 at u = 2048 exactly
    piece = Piece(4096, (0, 1 << 20), (0,))
    with pytest.raises(SegmentOverflow, match="tick 2048"):
        piece_values(piece)
    values = piece_values(Piece(2048, (0, 1 << 20), (0,)))  # 2^20 u / 2^14 = 64 u, saturated
    assert values[511] == 64 * 511 and values[512] == 32767 and values[-1] == 32767


# --------------------------------------------------------------------------- the fitter


@pytest.mark.parametrize("name", EXAMPLE_NAMES)
def test_the_examples_are_within_1_lsb_at_every_tick_and_exact_at_both_ends(payloads, fits, name):
    payload, fit = payloads[name], fits[name]
    # every piece's ticks evaluated one at a time by the scalar twin of the C
    values = np.array([[eval_words(p.words(), u) for p in pieces for u in range(p.length)]
                       for pieces in fit.wheels]).T
    assert values.shape == payload.shape
    assert np.abs(values - payload.astype(np.int64)).max() <= 1
    np.testing.assert_array_equal(values[0], payload[0])
    np.testing.assert_array_equal(values[-1], payload[-1])
    np.testing.assert_array_equal(fit.values(), values)


def test_the_case_study_is_at_least_40_times_smaller_than_its_rows(payloads, fits) -> None:
    payload, fit = payloads["table3"], fits["table3"]
    body = fit.words()
    assert fit.body_bytes == body.nbytes  # the bytes counted are the bytes stored
    assert payload.nbytes / body.nbytes >= 40, (payload.nbytes, body.nbytes)
    # the short examples have fewer ticks per joint: smaller, but not 40x (see FIRMWARE.md)
    for name in ("fig2", "table2"):
        assert payloads[name].nbytes / fits[name].body_bytes >= 5


rough = hnp.arrays(np.int16, st.tuples(st.integers(1, 300), st.integers(1, 3)))


@settings(max_examples=40, deadline=None)
@given(payload=rough)
def test_any_payload_is_fitted_within_1_lsb(payload: np.ndarray) -> None:
    fit = fit_payload(payload)
    values = fit.values().astype(np.int32)
    assert np.abs(values - payload).max() <= 1
    np.testing.assert_array_equal(values[[0, -1]], payload[[0, -1]])
    assert parse_body(fit.words().tolist(), payload.shape[1], payload.shape[0]) == \
        [list(w) for w in fit.wheels]


@pytest.mark.parametrize("kind", ["steps", "full-swing", "saw", "long-flat", "long-ramp"])
def test_rough_and_long_columns(kind: str) -> None:
    t = np.arange(70_000 if kind.startswith("long") else 4_000)
    column = {"steps": np.where((t // 500) % 2 == 0, 3000, -3000),
              "full-swing": np.where(t % 2 == 0, 32767, -32768),
              "saw": (t % 997) * 30 - 15000,
              "long-flat": np.full(t.size, -1234),
              "long-ramp": np.rint(-30000 + t * (60000 / t.size))}[kind]
    payload = np.asarray(column, dtype=np.int16)[:, None]
    fit = fit_payload(payload)
    assert np.abs(fit.values().astype(np.int32) - payload).max() <= 1
    if kind in ("long-flat", "long-ramp"):  # one piece per 32767 ticks at most
        assert fit.pieces <= 3


def test_a_one_row_table() -> None:
    fit = fit_payload(np.array([[5, -7, 32767]], dtype=np.int16))
    assert fit.values().tolist() == [[5, -7, 32767]] and fit.pieces == 3


# --------------------------------------------------------------------------- tick by tick


def test_the_player_plays_the_body_tick_by_tick_then_holds(payloads, fits) -> None:
    fit = fits["table2"]
    player = SegmentPlayer(fit.words().tolist(), fit.n_wheels, fit.rows)
    ticks = [player.next() for _ in range(fit.rows + 3)]
    assert all(playing for playing, _ in ticks[:fit.rows])
    assert not any(playing for playing, _ in ticks[fit.rows:])
    np.testing.assert_array_equal(np.array([v for _, v in ticks[:fit.rows]]), fit.values())
    assert ticks[-1][1] == tuple(fit.values()[-1])


def test_a_cursor_without_a_piece_holds_its_last_value() -> None:
    cursor = WheelCursor()
    cursor.load(Piece(2, (100 << OUT_SHIFT, 1 << 20), (6,)).words())  # 100 + u
    assert [cursor.tick() for _ in range(2)] == [(100, False), (101, True)]
    cursor.load(None)
    assert cursor.tick() == (101, True)


@pytest.mark.parametrize("edit,match", [
    (lambda w: w[:-1], "needs|ends"), (lambda w: w + [0], "left"),
    (lambda w: [w[0] + 1] + w[1:], "wheel 0: the pieces cover"), (lambda w: [0] + w[1:], "0 ticks"),
])
def test_bad_bodies_are_refused(fits, edit, match) -> None:
    fit = fits["fig2"]
    with pytest.raises(SegmentError, match=match):
        parse_body(edit(fit.words().tolist()), fit.n_wheels, fit.rows)
    with pytest.raises(SegmentError, match="ticks"):
        parse_body(fit.words().tolist(), fit.n_wheels, fit.rows + 1)


# --------------------------------------------------------------------------- machine independence


def test_the_fit_does_not_depend_on_the_blas_build() -> None:
    code = ("import sys, json, zlib; from streamer.mission import load_mission; "
            "from streamer.tablebuild import build_table; from streamer.segments import fit_payload; "
            f"t, _ = build_table(load_mission({str(EXAMPLES / 'table3.toml')!r})); "
            "w = fit_payload(t.payload_lsb()).words(); print(json.dumps([len(w), zlib.crc32(w.tobytes())]))")
    results = []
    for extra in ({}, {"OPENBLAS_CORETYPE": "Haswell", "OPENBLAS_L2_SIZE": "512"}):
        proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, env=cli_env(extra),
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, proc.stderr
        results.append(json.loads(proc.stdout))
    assert results[0] == results[1]


def test_body_words_are_what_parse_body_reads(fits) -> None:
    fit = fits["table3"]
    assert body_words(fit.wheels).tolist() == fit.words().tolist()
    assert [len(w) for w in parse_body(fit.words().tolist(), 3, fit.rows)] == [len(w) for w in fit.wheels]
