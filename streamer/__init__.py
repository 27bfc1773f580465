"""omnistream: trajectory planning and fixed-rate wheel-setpoint streaming for omni bases.

Layers (an arrow only points downwards)::

    cli  ->  loop  ->  transport          (real time: index a finished table, send)
     |        |
     +-> table -> kinematics -> planner -> mission   (precompute: pure numpy)

``firmware_protocol`` (a sibling package) defines the wire format and imports
nothing from here.  Importing ``streamer`` touches no hardware and needs no
optional dependency.
"""

__version__ = "0.1.0"
