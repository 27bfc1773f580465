"""The stream options' defaults, in a module that imports nothing.

The command line shows them in its help without loading the loop, the buffered player or
the handshake (``omnistream plan`` never needs those); the modules that use them take
them from here.
"""

from __future__ import annotations

DEFAULT_SPIN_NS = 30_000  # the loop spins this long before each deadline (a sleep's wake-up latency)
DEFAULT_LEAD_MS = 100.0  # buffered playback: rows sent this far ahead of the firmware's play index
# a dry run's simulated base is no MCU: its ring and lead cover a host stall of a second
DRY_RUN_LEAD_MS = 1000.0
DEFAULT_HANDSHAKE_MS = 500.0  # how long to wait for the firmware's answer to CONFIG
# no STATUS this long while streaming is a fault: three STATUS periods (10 ms), at least 50 ms
DEFAULT_SILENCE_MS = 50.0
MAX_SKIPPED_AUTO = "auto"  # --max-skipped: the rows of one watchdog period (native, real link)
