"""Bus load: the worst-case CAN frame formula against the bit-by-bit frame layout,
native CAN and serial load, and the busload command."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from firmware_protocol import (ProtocolError, can_frame_bits, encode_serial_setpoint, native_can_load,
                               serial_frame_bytes, serial_load)
from firmware_protocol.busload import can_load

REPO = Path(__file__).resolve().parent.parent
# Fields of a classic data frame in bits: SOF, id, (SRR, IDE, id ext), RTR, control, CRC.
STUFFABLE_STANDARD = 1 + 11 + 1 + 1 + 1 + 4 + 15  # SOF, id, RTR, IDE, r0, DLC, CRC
STUFFABLE_EXTENDED = 1 + 11 + 1 + 1 + 18 + 1 + 2 + 4 + 15  # SOF, id, SRR, IDE, id ext, RTR, r1 r0, DLC, CRC
TAIL = 1 + 2 + 7 + 3  # CRC delimiter, ACK slot + delimiter, EOF, intermission


@pytest.mark.parametrize("dlc", range(9))
@pytest.mark.parametrize("extended, header, closed_form", [(False, STUFFABLE_STANDARD, 55),
                                                          (True, STUFFABLE_EXTENDED, 80)])
def test_worst_case_bits_equal_the_davis_formula_and_the_closed_form(dlc, extended, header, closed_form):
    stuffable = header + 8 * dlc
    davis = stuffable + TAIL + (stuffable - 1) // 4
    assert can_frame_bits(dlc, extended) == davis == closed_form + 10 * dlc
    assert can_frame_bits(dlc, extended, stuffing=False) == stuffable + TAIL


def test_native_4_wheels_1khz_on_1mbit():
    load = native_can_load(4, 1000, 1_000_000)
    assert load.worst_bits_per_s == 1000 * (135 + 95)
    assert load.load == pytest.approx(0.23) and load.nominal_load == pytest.approx(0.19)
    assert load.frames_per_s == 2000


@pytest.mark.parametrize("n_wheels, frames", [(1, 2), (4, 2), (5, 3), (8, 3)])
def test_native_frames_per_tick(n_wheels, frames):
    assert native_can_load(n_wheels, 1.0, 1e6).frames_per_s == frames


def test_feedback_adds_its_frames():
    base = native_can_load(8, 1000, 1e6)
    with_feedback = native_can_load(8, 1000, 1e6, feedback_rate_hz=100)
    assert with_feedback.worst_bits_per_s - base.worst_bits_per_s == 100 * 3 * 135


@pytest.mark.parametrize("n_wheels", range(1, 9))
def test_serial_frame_bytes_equal_the_encoder(n_wheels):
    assert serial_frame_bytes(n_wheels) == len(encode_serial_setpoint(0, 1, [-1] * n_wheels))
    load = serial_load(n_wheels, 1000, 1_000_000)
    assert load.worst_bits_per_s == 10 * 1000 * serial_frame_bytes(n_wheels)


def test_extended_can_load():
    assert can_load([8, 8], 100, 250_000, extended=True).worst_bits_per_s == 100 * 2 * 160


@pytest.mark.parametrize("call", [lambda: can_frame_bits(9), lambda: can_frame_bits(-1),
                                  lambda: native_can_load(0, 1000, 1e6), lambda: native_can_load(9, 1000, 1e6),
                                  lambda: native_can_load(4, 0, 1e6), lambda: serial_load(4, 1000, 0),
                                  lambda: serial_load(4, float("nan"), 1e6)])
def test_bad_parameters_raise(call):
    with pytest.raises(ProtocolError):
        call()


def run_busload(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "firmware_protocol", "busload", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=60)


def test_busload_command_prints_the_native_figures():
    proc = run_busload("--wheels", "4", "--rate", "1000", "--bitrate", "1000000", "--baud", "1000000")
    assert proc.returncode == 0, proc.stderr
    assert "135 (DLC 8) + 95 (DLC 4) = 230 bits" in proc.stdout
    assert "230000 bit/s of 1000000 = 23.0 %" in proc.stdout
    assert "180000 bit/s of 1000000 = 18.0 %" in proc.stdout  # 0x00 + 15 bytes + COBS byte + 0x00


@pytest.mark.parametrize("args", [("--wheels", "9"), ("--rate", "-5"), ("--bitrate", "fast")])
def test_busload_command_rejects_bad_arguments(args):
    proc = run_busload(*args)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


def test_busload_command_flags_an_overloaded_link():
    proc = run_busload("--wheels", "8", "--baud", "115200")
    assert proc.returncode == 0, proc.stderr
    assert "225.7 %" in proc.stdout and "exceeds the link capacity" in proc.stdout
    lines = proc.stdout.splitlines()
    flagged = [lines[i - 1] for i, line in enumerate(lines) if "exceeds" in line]
    assert len(flagged) == 2 and all("serial" in line for line in flagged)  # CAN at 1 Mbit/s is fine
