"""Device I/O: frame layouts, codecs and transports (CAN, serial).

The only package that touches bytes or ``can.Message``; the rest of turretd speaks SI units.
"""
