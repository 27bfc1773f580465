"""A motor model for where there is no motor: what the emulated firmware reports as measured.

The simulated base of ``omnistream stream --dry-run`` and ``python -m firmware_protocol
emulate`` (``c/omni_emulator_motor.h``, the same model in C) drive no motor; they apply
each output through this model and send FEEDBACK with the result:

* a first-order lag of time constant ``lag_s`` (the usual model of a velocity loop): the
  output u_k holds for one tick period T, and the motor's speed follows it exactly,
  y_{k+1} = u_k + (y_k - u_k) exp(-T / lag_s) (0: no lag, y_{k+1} = u_k);
* a per-wheel scale (``wheel_scale``: 1.02 for a wheel 2 % larger than the model, or a
  wheel that slips the other way): the reported speed is scale x y;
* Gaussian noise of ``noise_radps`` (rad/s at the motor, scale x LSB) per reported value,
  from a generator seeded with ``seed`` (the same run gives the same noise);
* FEEDBACK ``feedback_hz`` times a second (0: none), on the tick where the count of
  reports due, floor(k x feedback / rate), goes up: tick 0, then every rate / feedback
  ticks on average (at most one per tick).

A report made at tick k says y_k, the speed at that tick, before the tick's own output
moves it.  Values are rounded to int16 LSB and saturated, as a firmware would send them.
"""

from __future__ import annotations

import argparse
import math
import random
from dataclasses import dataclass
from typing import Sequence

from .definition import DEFAULT_FEEDBACK_HZ, INT16_MAX, INT16_MIN, MAX_WHEELS
MAX_LAG_MS = 10_000.0
MAX_WHEEL_SCALE = 10.0
MAX_NOISE_RADPS = 100.0
MAX_FEEDBACK_HZ = 100_000.0


@dataclass(frozen=True)
class MotorModel:
    """The model's parameters (see the module docstring); the default is an ideal motor
    reporting at ``DEFAULT_FEEDBACK_HZ``."""

    lag_s: float = 0.0
    wheel_scale: tuple[tuple[int, float], ...] = ()  # (wheel, scale); unlisted wheels 1.0
    noise_radps: float = 0.0
    seed: int = 0
    feedback_hz: float = DEFAULT_FEEDBACK_HZ

    def scales(self, n_wheels: int) -> tuple[float, ...]:
        """The scale of each of ``n_wheels`` wheels."""
        given = dict(self.wheel_scale)
        return tuple(given.get(i, 1.0) for i in range(n_wheels))

    def problem(self, n_wheels: int) -> tuple[str, str, str] | None:
        """What is wrong with these parameters for ``n_wheels`` wheels, as (option with its
        value, what is wrong, the fix), or None."""
        if not (math.isfinite(self.lag_s) and 0.0 <= self.lag_s * 1e3 <= MAX_LAG_MS):
            return (f"--motor-lag-ms {self.lag_s * 1e3:g}", f"must be 0..{MAX_LAG_MS:g} ms",
                    "e.g. --motor-lag-ms 30")
        for wheel, scale in self.wheel_scale:
            if not 0 <= wheel < n_wheels:
                return (f"--wheel-scale {wheel}={scale:g}",
                        f"there is no wheel {wheel} on a {n_wheels}-wheel base",
                        f"name a wheel 0..{n_wheels - 1}")
        if not (math.isfinite(self.noise_radps) and 0.0 <= self.noise_radps <= MAX_NOISE_RADPS):
            return (f"--feedback-noise {self.noise_radps:g}",
                    f"must be 0..{MAX_NOISE_RADPS:g} rad/s", "e.g. --feedback-noise 0.05")
        if not 0 <= self.seed < 2**32:
            return (f"--feedback-seed {self.seed}", "must be 0..4294967295",
                    "e.g. --feedback-seed 1")
        if not (math.isfinite(self.feedback_hz) and 0.0 <= self.feedback_hz <= MAX_FEEDBACK_HZ):
            return (f"--feedback-hz {self.feedback_hz:g}", f"must be 0..{MAX_FEEDBACK_HZ:g} Hz",
                    f"e.g. --feedback-hz {DEFAULT_FEEDBACK_HZ:g}, or 0 for no FEEDBACK")
        return None

    def describe(self) -> str:
        """One phrase: ``lag 30 ms, wheel 0 x 1.02, noise 0.05 rad/s, FEEDBACK 100 Hz``."""
        parts = [f"lag {self.lag_s * 1e3:g} ms"] if self.lag_s else []
        parts += [f"wheel {w} x {s:g}" for w, s in self.wheel_scale]
        parts += [f"noise {self.noise_radps:g} rad/s (seed {self.seed})"] if self.noise_radps else []
        parts.append(f"FEEDBACK {self.feedback_hz:g} Hz" if self.feedback_hz else "no FEEDBACK")
        return ", ".join(parts)


def _saturate(value: float) -> int:
    return int(min(max(round(value), INT16_MIN), INT16_MAX))


class MotorBank:
    """The motors of one firmware, stepped once per tick (single thread)."""

    def __init__(self, model: MotorModel, n_wheels: int, rate_hz: float,
                 scale_radps_per_lsb: float) -> None:
        period_s = 1.0 / rate_hz
        self.model = model
        self._keep = math.exp(-period_s / model.lag_s) if model.lag_s > 0 else 0.0
        self._speed = [0.0] * n_wheels              # LSB at the motor, now
        self._gain = model.scales(n_wheels)
        self._noise_lsb = model.noise_radps / scale_radps_per_lsb
        self._rng = random.Random(model.seed)
        self._rate_mhz = max(1, round(rate_hz * 1000.0))
        self._feedback_mhz = round(model.feedback_hz * 1000.0)
        self._tick = 0
        self.reports = 0

    def _due(self) -> bool:
        """Whether this tick reports: floor(k x feedback / rate) went up (tick 0 reports)."""
        k, f, r = self._tick, self._feedback_mhz, self._rate_mhz
        return f > 0 and (k == 0 or (k * f) // r != ((k - 1) * f) // r)

    def step(self, output_lsb: Sequence[int]) -> tuple[int, ...] | None:
        """One tick with ``output_lsb`` applied from now: the measured speeds (int16 LSB) when
        FEEDBACK is due at this tick (before the output moves the motors), else None."""
        measured = None
        if self._due():
            noise, rng = self._noise_lsb, self._rng
            measured = tuple(_saturate(g * y + (rng.gauss(0.0, noise) if noise else 0.0))
                             for g, y in zip(self._gain, self._speed))
            self.reports += 1
        keep = self._keep
        self._speed = [u + (y - u) * keep for u, y in zip(output_lsb, self._speed)]
        self._tick += 1
        return measured


# ------------------------------------------------------------------ command line


def wheel_scale_option(text: str) -> list[tuple[int, float]]:
    """``--wheel-scale 0=1.02`` or ``0=1.02,2=0.98`` (an argparse type)."""
    pairs = []
    for item in text.split(","):
        wheel, sep, scale = item.strip().partition("=")
        try:
            pair = (int(wheel), float(scale))
        except ValueError:
            pair = None
        if not sep or pair is None or not (0 <= pair[0] < MAX_WHEELS and math.isfinite(pair[1])
                                           and 0.0 < pair[1] <= MAX_WHEEL_SCALE):
            raise argparse.ArgumentTypeError(
                f"{item.strip()!r} is not WHEEL=SCALE with a wheel 0..{MAX_WHEELS - 1} and a "
                f"scale in (0, {MAX_WHEEL_SCALE:g}] (e.g. 0=1.02)")
        pairs.append(pair)
    return pairs


def add_motor_arguments(parser: argparse.ArgumentParser, title: str) -> None:
    """The motor model's options, in a group ``title`` (None defaults: not given)."""
    group = parser.add_argument_group(title)
    group.add_argument("--motor-lag-ms", type=float, default=None, metavar="MS",
                       help="first-order lag of every motor, time constant in ms (default 0)")
    group.add_argument("--wheel-scale", type=wheel_scale_option, action="append", default=None,
                       metavar="W=S", help="wheel W reports S times its speed (a radius error or "
                       "slip), e.g. 0=1.02; repeatable or comma-separated")
    group.add_argument("--feedback-noise", type=float, default=None, metavar="RADPS",
                       help="Gaussian noise on each reported speed, rad/s at the motor (scale x "
                            "LSB; default 0)")
    group.add_argument("--feedback-seed", type=int, default=None, metavar="N",
                       help="seed of the noise (default 0: the same noise every run)")
    group.add_argument("--feedback-hz", type=float, default=None, metavar="HZ",
                       help=f"FEEDBACK frames a second (default {DEFAULT_FEEDBACK_HZ:g}; 0: none)")


MOTOR_OPTIONS = ("motor_lag_ms", "wheel_scale", "feedback_noise", "feedback_seed", "feedback_hz")


def given_motor_options(args: argparse.Namespace) -> list[str]:
    """The motor options given on the command line, as ``--name``."""
    return ["--" + name.replace("_", "-") for name in MOTOR_OPTIONS
            if getattr(args, name, None) is not None]


def model_from_args(args: argparse.Namespace,
                    feedback_hz: float = DEFAULT_FEEDBACK_HZ) -> MotorModel:
    """The model the options describe (``feedback_hz`` when ``--feedback-hz`` is not given)."""
    lag_ms = args.motor_lag_ms
    scales: dict[int, float] = {}
    for group in args.wheel_scale or ():
        scales.update(group)  # a wheel named twice: the last one counts
    return MotorModel(lag_s=0.0 if lag_ms is None else lag_ms / 1e3,
                      wheel_scale=tuple(sorted(scales.items())),
                      noise_radps=args.feedback_noise or 0.0,
                      seed=args.feedback_seed or 0,
                      feedback_hz=feedback_hz if args.feedback_hz is None else args.feedback_hz)
