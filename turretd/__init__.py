"""turretd: real-time control daemon for ship-borne electro-optical turrets.

The core speaks SI units (rad, rad/s, A, V, s). Control laws live in
:mod:`turretd.control`, the plant physics in :mod:`plantsim`, byte-level device
I/O in :mod:`drivers`.
"""

__version__ = "0.1.0"
