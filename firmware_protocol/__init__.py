"""firmware_protocol: the omnistream wire contract, defined once.

The message definitions, CRCs, COBS framing, DBC and C header generation and
table dump formats live here.  Imports nothing from ``streamer``.
"""
