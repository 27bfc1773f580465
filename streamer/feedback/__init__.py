"""Feedback: what the wheels did, per wheel and as odometry, beside what was sent.

Reading (``decoders``, ``units``, ``readers``) happens on a thread of its own, into a
preallocated store (``samples``); everything else is computed after the stream
(``analysis``, ``odometry``, ``report``) or by the ``--feedback-log`` writer thread
(``log``).  User documentation: streamer/FEEDBACK.md.
"""

from __future__ import annotations

from .analysis import WheelTracking, estimate_lag, track_wheel
from .odometry import Odometry, integrate_odometry
from .plan import CommandedPlan
from .readers import (Cia402Reader, FrameReader, NativeCanReader, OdriveReader, VescReader,
                      WheelSpeeds, native_message_speeds)
from .report import FeedbackReport, OdometryReport, analyse
from .samples import FeedbackSamples, capacity_for
from .units import (WheelConversion, cia402_conversion, native_conversion, odrive_conversion,
                    vesc_conversion)

__all__ = [
    "Cia402Reader", "CommandedPlan", "FeedbackReport", "FeedbackSamples", "FrameReader",
    "NativeCanReader", "Odometry", "OdometryReport", "OdriveReader", "VescReader",
    "WheelConversion", "WheelSpeeds", "WheelTracking", "analyse", "capacity_for",
    "cia402_conversion", "estimate_lag", "integrate_odometry", "native_conversion",
    "native_message_speeds", "odrive_conversion", "track_wheel", "vesc_conversion",
]
