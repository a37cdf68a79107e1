"""The plant simulator: turret physics, the driver's current loop, sensors, ship motion.

Its physics is callable directly for fast offline studies (:class:`TurretPlant`, stepped
in simulated time); the device-level simulator that plays encoder, gyro and driver on a
bus is built on the same objects.
"""

from turretd.control.motor_model import MotorModel

from .axis import AxisPlant
from .motor import discretize
from .sensors import Encoder, Gyro
from .ship import ShipMotion, sea_state_parameters
from .turret import TurretPlant

__all__ = ["AxisPlant", "Encoder", "Gyro", "MotorModel", "ShipMotion",
           "TurretPlant", "discretize", "sea_state_parameters"]
