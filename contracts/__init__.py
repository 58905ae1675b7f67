"""The shared contracts at the bottom of the layers: what every other package agrees on.

- ``geometry``: mirror <-> moment-grid coordinates and the ALP_DATA_BINARY_TOPDOWN packing;
- ``ports``: the three instrument ports (Projector, PatternDMD, Detector), their data types
  and errors; every driver, emulated or real, subclasses them;
- ``protocol``: the wire protocol the serial/TCP instruments speak, and the one server loop
  (``protocol.server``) every instrument, emulated or the controller's console, runs;
- ``timeline``: integer-ns clocks and the exact overlaps of intervals;
- ``patterns``: the pattern math (the moment patterns S1–S3, dithering, bit-planes);
- ``limits`` and ``units``: the constants and conversions, each defined once;
- ``strict_toml``: the one reader and checker of TOML files (scenes, bench configs);
- ``files``: the one way to write a file (refuse to overwrite, replace atomically).

Nothing here imports bench physics, the controller or the application.
"""
