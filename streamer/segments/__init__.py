"""Polynomial segments: a table's int16 payload as per-wheel fixed-point pieces, within 1 LSB.

:func:`fit_payload` (and :func:`fit_table` for a :class:`~streamer.table.SetpointTable`) gives a
:class:`SegmentFit`; the piece format and its evaluators are ``firmware_protocol.segments`` (the twin
of ``c/omni_segments.h``).
"""

from __future__ import annotations

from .fit import FIT_TOLERANCE_LSB, MAX_ERROR_LSB, SegmentFit, fit_payload, fit_wheel

__all__ = ["FIT_TOLERANCE_LSB", "MAX_ERROR_LSB", "SegmentFit", "fit_payload", "fit_wheel"]
