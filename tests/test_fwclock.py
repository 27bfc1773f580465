"""The firmware clock model (streamer.fwclock) against synthetic CLOCK pages whose truth is known:
a firmware tick period off by a drift, an unknown offset, receive jitter, pages that waited (a
UART FIFO, a kernel buffer, a chunk read at once), a host stall that stamps a burst of pages at
its end, a firmware whose clock paused or leapt (QEMU's SysTick), and the 32-bit wrap."""

from __future__ import annotations

import math

import numpy as np
import pytest

from streamer.fwclock import TICK_MOD, FirmwareClock, unwrap_tick

NOMINAL_HZ = 1000.0
PAGE_EVERY = 10          # ticks between CLOCK pages (10 ms at 1 kHz)
MIN_DELAY_NS = 150_000   # the link's shortest delay


def pages(ppm: float, seconds: float, *, seed: int = 1, jitter_ns: float = 200_000,
          waited: float = 0.0, stall: tuple[float, float] | None = None,
          jump: tuple[float, float] | None = None, tick0: int = 12_345, host0: float = 7e9):
    """(tick, receive stamp, true host time of the tick) of each page: ticks of (1 + ppm/1e6) x the
    nominal period from ``tick0`` at ``host0``; each stamp late by the minimum delay plus an
    exponential jitter; a share ``waited`` of the pages 5..50 ms late; ``stall`` = (from s, to s):
    the pages sent meanwhile stamped together at its end; ``jump`` = (at s, by s): the firmware's
    clock shifts (a pause > 0: its ticks come later from then on)."""
    rng = np.random.default_rng(seed)
    period = 1e9 / NOMINAL_HZ * (1 + ppm / 1e6)
    out = []
    for k in range(0, int(seconds * NOMINAL_HZ / (1 + ppm / 1e6)), PAGE_EVERY):
        true = host0 + k * period
        if jump is not None and k * period >= jump[0] * 1e9:
            true += jump[1] * 1e9
        stamp = true + MIN_DELAY_NS + rng.exponential(jitter_ns)
        if waited and rng.random() < waited:
            stamp += rng.uniform(5e6, 50e6)
        if stall is not None and stall[0] * 1e9 <= true - host0 < stall[1] * 1e9:
            stamp = host0 + stall[1] * 1e9 + MIN_DELAY_NS + rng.uniform(0, 100_000)
        out.append((tick0 + k, int(stamp), true))
    return out


def fed(samples) -> FirmwareClock:
    clock = FirmwareClock(NOMINAL_HZ)
    for tick, stamp, _ in samples:
        clock.add(tick, stamp)
    return clock


def worst_error_ms(clock: FirmwareClock, samples, last: int = 100) -> float:
    """The fit's host time of the last pages' ticks against their true time (+ the minimum delay:
    the envelope is the earliest a page can arrive), in ms."""
    return max(abs(clock.host_ns(t) - (true + MIN_DELAY_NS)) for t, _, true in samples[-last:]) / 1e6


@pytest.mark.parametrize("ppm", [-20_000.0, -100.0, 0.0, 100.0, 20_000.0, 111_111.0])
def test_the_fit_finds_the_period_and_the_offset(ppm):
    samples = pages(ppm, 30.0)
    clock = fed(samples)
    assert abs(clock.ppm - ppm) < 30  # 30 ppm of a 1 ms tick is 30 ns: the jitter is 200 us
    assert abs(clock.summary().ppm - ppm) < 30
    assert worst_error_ms(clock, samples) < 0.3
    assert clock.set_aside == 0 and clock.moves == 0
    # the two directions agree
    tick = samples[-1][0] + 500
    assert clock.tick(clock.host_ns(tick)) == pytest.approx(tick, abs=1e-6)


def test_pages_that_waited_are_set_aside_and_do_not_move_the_fit():
    samples = pages(20_000.0, 20.0, waited=0.1)
    clock = fed(samples)
    assert abs(clock.ppm - 20_000) < 50
    assert worst_error_ms(clock, samples) < 0.3
    assert clock.set_aside >= 0.08 * len(samples)
    # a plain least-squares line through every page is pulled up by them (the filter matters)
    ticks = np.array([t for t, _, _ in samples], float)
    stamps = np.array([s for _, s, _ in samples], float)
    slope, icept = np.polyfit(ticks - ticks[0], stamps, 1)
    naive_ms = max(abs(icept + (t - ticks[0]) * slope - (true + MIN_DELAY_NS))
                   for t, _, true in samples[-100:]) / 1e6
    assert naive_ms > 1.0 > worst_error_ms(clock, samples)


def test_a_host_stall_stamps_a_burst_late_and_the_fit_keeps_its_course():
    samples = pages(-20_000.0, 12.0, stall=(6.0, 6.1))
    clock = FirmwareClock(NOMINAL_HZ)
    errors = []
    for tick, stamp, true in samples:
        clock.add(tick, stamp)
        errors.append(abs(clock.fit.tick(true + MIN_DELAY_NS) - tick))
    assert clock.set_aside >= 5 and clock.moves == 0
    assert max(errors[len(errors) // 4:]) < 0.5  # never half a tick off once warmed up
    assert abs(clock.ppm + 20_000) < 50


@pytest.mark.parametrize("shift_s", [0.1, -0.06])
def test_a_clock_that_paused_or_leapt_is_followed_within_half_a_second(shift_s):
    # QEMU's emulated SysTick at 900 ticks/s that loses 100 ms (or gains 60 ms) at 5 s
    samples = pages(111_111.0, 9.0, jump=(5.0, shift_s))
    clock = FirmwareClock(NOMINAL_HZ)
    late = []
    for tick, stamp, true in samples:
        clock.add(tick, stamp)
        if true - samples[0][2] > 5.5e9 + shift_s * 1e9:
            late.append(abs(clock.fit.tick(true + MIN_DELAY_NS) - tick))
    assert clock.moves == 1
    assert max(late) < 1.0
    assert abs(clock.ppm - 111_111) < 500


def test_warming_up_with_a_clock_11_percent_slow():
    # the nominal period is 11 % off: the first pages must not be mistaken for waiting ones
    samples = pages(111_111.0, 1.0)
    clock = fed(samples)
    assert clock.set_aside == 0 and clock.fit.fitted
    assert abs(clock.ppm - 111_111) < 2_000


def test_the_tick_counter_unwraps_and_going_back_shows():
    assert unwrap_tick(5, None) == 5
    last = TICK_MOD - 3
    assert unwrap_tick(2, last) == TICK_MOD + 2  # wrapped: 5 ticks on
    assert unwrap_tick(TICK_MOD - 10, last) == last - 7  # back: below the last
    assert unwrap_tick(0, 123_456) < 123_456  # a restarted counter


def test_before_any_page_nothing_is_guessed():
    clock = FirmwareClock(NOMINAL_HZ)
    assert clock.fit is None
    with pytest.raises(ValueError):
        clock.host_ns(10)
    assert "not measured" in clock.summary().line()


def test_the_report_line_names_the_rate_the_error_and_its_sense():
    slow = fed(pages(20_000.0, 5.0)).summary()
    assert slow.ppm is not None and math.isclose(slow.ppm, 20_000, abs_tol=50)
    assert f"{slow.mean_hz:.2f} ticks/s for 1000 Hz: {slow.ppm:+.0f} ppm (slow)" in slow.line()
    assert math.isclose(slow.mean_hz, 1000 / 1.02, abs_tol=0.05)
    fast = fed(pages(-20_000.0, 5.0)).summary()
    assert fast.ppm is not None and math.isclose(fast.ppm, -20_000, abs_tol=50) and "(fast)" in fast.line()
