"""The feedback options of ``stream`` and ``demo``: what is read back, the log, the dry run's
motor model (streamer/FEEDBACK.md)."""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from firmware_protocol.definition import DEFAULT_FEEDBACK_HZ
from firmware_protocol.motor import add_motor_arguments, given_motor_options, model_from_args

if TYPE_CHECKING:
    from ..feedback.recorder import FeedbackOptions


def add_feedback_options(p: argparse.ArgumentParser) -> None:
    """``--feedback``/``--no-feedback``, ``--feedback-log`` and the motor model's options."""
    fb = p.add_argument_group("feedback (what the wheels did; streamer/FEEDBACK.md)")
    fb.add_argument("--feedback", dest="feedback", action="store_true", default=None,
                    help="read the controllers' measured speeds back and report them (the "
                         "default where they send them: native FEEDBACK when it arrives, "
                         "ODrive/VESC/CANopen when their rate key is > 0)")
    fb.add_argument("--no-feedback", dest="feedback", action="store_false",
                    help="read nothing back")
    fb.add_argument("--feedback-log", metavar="FILE.csv",
                    help="write every feedback sample as it arrives: t, commanded and measured "
                         "per wheel, odometry and planned pose (draw it with plot --feedback)")
    add_motor_arguments(p, "simulated base's motor model (--dry-run; FEEDBACK at --feedback-hz, "
                           f"default [stream] feedback_rate_hz, {DEFAULT_FEEDBACK_HZ:g})")


def feedback_options(args: argparse.Namespace, feedback_rate_hz: float) -> FeedbackOptions:
    """The session's feedback options from the command line (``feedback_rate_hz``: the
    stream's, the motor model's rate unless ``--feedback-hz`` is given)."""
    from ..feedback.recorder import FeedbackOptions
    given = tuple(given_motor_options(args))
    return FeedbackOptions(read=args.feedback, log_path=args.feedback_log,
                           motor=model_from_args(args, feedback_rate_hz) if given else None,
                           motor_options=given)
