"""omnistream: trajectory planning and fixed-rate wheel-setpoint streaming for omni bases.

The layers, threads and clocks, and the path of one setpoint to the wire, are
described in ``streamer/ARCHITECTURE.md``.  ``firmware_protocol`` (a sibling
package) defines the wire format and imports nothing from here.  Importing
``streamer`` touches no hardware and needs no optional dependency.
"""

__version__ = "0.1.0"
