"""pytest configuration shared by every test module."""

from __future__ import annotations

import os

os.environ.setdefault("MPLBACKEND", "Agg")
