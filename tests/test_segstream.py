"""The host-side segment encoders (firmware_protocol.segstream) and the segments link load
(firmware_protocol.segload, ``busload --segments``): the frames decode back to the pieces (by the
protocol's decoders), in send order; ``ring_free`` is exactly when the firmware's ring (the Python
twin of the receiver) takes a piece; the busiest window and the ring's lead against brute force;
bad input to the CLI is one line and exit 2."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from firmware_protocol import ControlClear, ControlPlay, Mode, decode_can_frame, decode_serial_frame
from firmware_protocol.messages import ControlSegmentData, ControlSegmentHead, SerialSegment
from firmware_protocol.errors import EncodeError
from firmware_protocol.receiver import Receiver, ReceiverConfig
from firmware_protocol.segdumps import SegmentsDump, read_segments_bin, segments_bin
from firmware_protocol.segload import busiest_window, ring_lead_ticks, segment_load
from firmware_protocol.segments import Piece, body_words
from firmware_protocol.segstream import encode_segments
from tests.helpers import cli_env
from tests.receiver_scripts import config, control
from tests.segment_scripts import fitted


@pytest.mark.parametrize("link, seq0", [("can", 65500), ("serial", 7)])
def test_the_frames_decode_back_to_the_pieces_in_start_order(link, seq0):
    fit = fitted("table2")
    stream = encode_segments(fit.wheels, link, seq0, base_id=0x140)
    assert stream.pieces == sum(len(w) for w in fit.wheels)
    assert list(stream.start) == sorted(stream.start)
    for i in range(stream.pieces):
        piece = fit.wheels[stream.wheel[i]][stream.number[i]]
        assert stream.start[i] == sum(p.length for p in fit.wheels[stream.wheel[i]][:stream.number[i]])
        if link == "serial":
            value = decode_serial_frame(stream.frames[i][0][1:-1])
            assert isinstance(value, SerialSegment) and value.coeff == piece.coeffs
            tag, start, head = value.tag, value.seq, value.head
        else:
            decoded = [decode_can_frame(fid, data, 0x140) for fid, data in stream.messages[i]]
            head_frame, data_frames = decoded[0], decoded[1:]
            assert isinstance(head_frame, ControlSegmentHead)
            assert all(isinstance(d, ControlSegmentData) for d in data_frames)
            assert [d.tag >> 3 & 3 for d in data_frames] == list(range(1, len(data_frames) + 1))
            raw = b"".join(bytes(d.data) for d in data_frames)
            coeffs = tuple(int.from_bytes(raw[k:k + 4], "little", signed=True) for k in range(0, 4 * len(piece.coeffs), 4))
            assert coeffs == piece.coeffs and not raw[4 * len(piece.coeffs):].strip(b"\x00")
            tag, start, head = head_frame.tag, head_frame.start, head_frame.head
            assert len(stream.frames[i]) == len(decoded) and all(len(r) == 16 for r in stream.frames[i])
        assert (tag & 7, tag >> 3) == (stream.wheel[i], stream.number[i] % 32)
        assert start == (seq0 + stream.start[i]) & 0xFFFF and head == piece.head


@pytest.mark.parametrize("ring, early", [(16, 0), (4, 0), (4, 1), (2, 1)])
def test_ring_free_is_when_the_firmware_takes_a_piece(ring, early):
    """Each piece sent when the twin's play index reaches ring_free (minus ``early``): on time every
    piece is taken and the table plays without a hole; one tick early, the ring refuses some."""
    fit = fitted("table2")
    stream = encode_segments(fit.wheels, "serial", 0, ring_pieces=ring)
    cfg = ReceiverConfig(3, accel_step_lsb=400, modes=Mode.LIVE | Mode.BUFFERED | Mode.SEGMENTS)
    rx = Receiver(cfg, segment_pieces=ring)
    for event in config(cfg, Mode.SEGMENTS, "serial") + control(cfg, ControlClear(0), "serial"):
        rx.feed_serial(event[1])
    rx.tick()
    sent, played = 0, []
    for k in range(stream.rows + 1):
        while sent < stream.pieces and stream.ring_free[sent] - early <= rx.snapshot().play:
            rx.feed_serial(stream.frames[sent][0])
            sent += 1
            if sent == stream.pieces:
                rx.feed_serial(stream.end[0])
        if k == 0:
            rx.feed_serial(control(cfg, ControlPlay(), "serial")[0][1])
        rx.tick()
        played.append(rx.snapshot().wheel_lsb)
    s = rx.snapshot()
    if early:
        assert s.counter("rejected_pieces") > 0
    else:
        assert s.counter("rejected_pieces") == 0 and s.counter("holes") == 0 and s.counter("underruns") == 0
        assert (np.array(played[:stream.rows]) == fit.values).all()


def test_busiest_window_and_ring_lead_against_brute_force():
    fit = fitted("table2")
    stream = encode_segments(fit.wheels, "serial")
    for window in (1, 10, 100, 400):
        first, bits, count = busiest_window(stream, window)
        brute = max(sum(b for b, s in zip(stream.bits, stream.start) if t <= s < t + window)
                    for t in range(stream.rows))
        assert bits == brute and count == sum(1 for s in stream.start if first <= s < first + window)
    for ring in (2, 4, 8):
        s = encode_segments(fit.wheels, "serial", ring_pieces=ring)
        brute = min(sum(p.length for p in pieces[j:j + ring - 1])
                    for pieces in fit.wheels for j in range(len(pieces) - ring + 1))
        assert ring_lead_ticks(s) == brute
    load = segment_load(stream, 1000.0, 115_200)
    on_wire = sum(len(f[0]) for f in stream.frames) * 10  # every byte on the wire, 8N1
    assert load.average.worst_bits_per_s == pytest.approx(on_wire / (stream.rows / 1000.0))
    assert load.peak.load >= load.average.load


def test_encoder_refusals():
    one = Piece(10, (1 << 14,), ())
    with pytest.raises(EncodeError, match="cover"):
        encode_segments([[one], [one, one]], "can")
    with pytest.raises(EncodeError, match="link"):
        encode_segments([[one]], "usb")
    with pytest.raises(EncodeError, match="wheels"):
        encode_segments([[one]] * 9, "can")


def test_busload_segments_prints_both_links_and_refuses_a_bad_file(tmp_path):
    fit = fitted("table2")
    body = body_words(fit.wheels)
    path = tmp_path / "t.bin"
    path.write_bytes(segments_bin(SegmentsDump(body, fit.rows, 3, 1000.0, 0.01, 40, 0)))
    assert read_segments_bin(path.read_bytes()).rows == fit.rows
    run = [sys.executable, "-m", "firmware_protocol", "busload", "--segments"]
    ok = subprocess.run(run + [str(path), "--baud", "115200"], env=cli_env(), capture_output=True, text=True)
    assert ok.returncode == 0 and "can:" in ok.stdout and "serial:" in ok.stdout and "115200" in ok.stdout
    bad = tmp_path / "bad.bin"
    bad.write_bytes(path.read_bytes()[:40] + b"\x00" * 4)
    for target in (bad, tmp_path / "missing.bin"):
        proc = subprocess.run(run + [str(target)], env=cli_env(), capture_output=True, text=True)
        assert proc.returncode == 2 and proc.stdout == "" and len(proc.stderr.strip().splitlines()) == 1
        assert str(target) in proc.stderr and "fix:" in proc.stderr and "Traceback" not in proc.stderr
