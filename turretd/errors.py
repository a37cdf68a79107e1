"""The one exception family of turretd.

Raised at setup and at I/O edges; library errors are wrapped with ``raise ... from err``.
Inside the control cycle nothing raises: laws return values and faults are latched.
"""


class TurretdError(Exception):
    """Base of every error turretd raises on purpose."""


class ConfigError(TurretdError):
    """A configuration value is missing, of the wrong type, out of range or inconsistent.

    ``key_path`` names the offending key, dotted from the file's root
    (for example ``axes.az.driver.voltage_limit_v``).
    """

    def __init__(self, key_path: str, reason: str, source: str | None = None):
        self.key_path = key_path
        self.reason = reason
        self.source = source
        where = f"{source}: " if source else ""
        super().__init__(f"{where}{key_path}: {reason}")


class UnitError(TurretdError, ValueError):
    """A quantity string could not be read (unknown unit, not a number)."""


class SimulationError(TurretdError):
    """The simulation could not be set up (bad combination of presets, axes, options)."""
