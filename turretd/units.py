"""Reading quantities with units from the command line and config files.

Everything inside turretd is SI: angles in rad, times in s. These helpers turn
``"10deg"``, ``"5 mrad"``, ``"1ms"`` or ``"30s"`` into those units and reject
anything else with a message that names the text and the units accepted.
"""

from __future__ import annotations

import math
import re

from .errors import UnitError

ANGLE_UNITS: dict[str, float] = {
    "rad": 1.0,
    "mrad": 1e-3,
    "urad": 1e-6,
    "deg": math.pi / 180.0,
    "°": math.pi / 180.0,
    "arcmin": math.pi / 180.0 / 60.0,
    "arcsec": math.pi / 180.0 / 3600.0,
}

TIME_UNITS: dict[str, float] = {
    "s": 1.0,
    "ms": 1e-3,
    "us": 1e-6,
    "µs": 1e-6,
    "min": 60.0,
}

FREQUENCY_UNITS: dict[str, float] = {"hz": 1.0, "khz": 1e3}

_QUANTITY = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*([^\d\s.+-][^\s]*)?\s*$")


def _parse(text: str, units: dict[str, float], default_unit: str, what: str) -> float:
    match = _QUANTITY.match(str(text))
    if not match:
        raise UnitError(f"cannot read {what} {text!r}: expected a number with a unit, "
                        f"one of {', '.join(units)}")
    value = float(match.group(1))
    unit = match.group(2) or default_unit
    key = unit if unit in units else unit.lower()
    if key not in units:
        raise UnitError(f"unknown {what} unit {unit!r} in {text!r}: use one of {', '.join(units)}")
    result = value * units[key]
    if not math.isfinite(result):
        raise UnitError(f"{what} {text!r} is not finite")
    return result


def parse_angle(text: str | float) -> float:
    """Angle in rad from ``"0.1"``, ``"0.1rad"``, ``"5mrad"``, ``"10deg"``; a bare number is rad."""
    if isinstance(text, (int, float)):
        return float(text)
    return _parse(text, ANGLE_UNITS, "rad", "angle")


def parse_duration(text: str | float) -> float:
    """Duration in s from ``"1ms"``, ``"30s"``, ``"250us"``; a bare number is s."""
    if isinstance(text, (int, float)):
        return float(text)
    return _parse(text, TIME_UNITS, "s", "duration")


def parse_frequency(text: str | float) -> float:
    """Frequency in Hz from ``"1kHz"``, ``"500Hz"``; a bare number is Hz."""
    if isinstance(text, (int, float)):
        return float(text)
    return _parse(text, FREQUENCY_UNITS, "hz", "frequency")
